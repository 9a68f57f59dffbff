/*
 * The C codec against the specification: every worked example of docs/PROTOCOL.md decodes to
 * the kind it is labelled with and encodes back to the same bytes, under the documented nonces
 * and run key; and malformed bytes are refused for the documented reasons.
 *
 *   cc -std=c99 -Wall -Wextra -Werror -pedantic -o test_protocol test_protocol.c
 *   ./test_protocol ../../docs/PROTOCOL.md
 *
 * bridge/tests/c_client.rs compiles and runs it (CI).
 */
#define QH_PROTOCOL_IMPLEMENTATION
#include "quadhil_protocol.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures = 0;

#define CHECK(cond, ...)                                       \
    do {                                                       \
        if (!(cond)) {                                         \
            fprintf(stderr, "%s:%d: failed: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                      \
            fprintf(stderr, "\n");                             \
            failures++;                                        \
        }                                                      \
    } while (0)

static const uint64_t CONTROLLER = 0x0123456789abcdefULL;
static const uint64_t PLANT = 0xfedcba9876543210ULL;

#define MAX_EXAMPLES 32

typedef struct {
    char name[32];
    uint8_t bytes[QH_MAX_MESSAGE + 512];
    size_t len;
} example;

static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *text = malloc((size_t)n + 1);
    if (!text || fread(text, 1, (size_t)n, f) != (size_t)n) {
        fclose(f);
        free(text);
        return NULL;
    }
    text[n] = '\0';
    fclose(f);
    return text;
}

/* The examples: "<!-- example: NAME -->", then a ```text block of hex bytes. */
static int examples(const char *doc, example *out) {
    int count = 0;
    const char *p = doc;
    const char *tag = "<!-- example: ";
    while ((p = strstr(p, tag)) != NULL && count < MAX_EXAMPLES) {
        p += strlen(tag);
        const char *end = strstr(p, " -->");
        if (!end || end - p >= (long)sizeof out[count].name) break;
        memcpy(out[count].name, p, (size_t)(end - p));
        out[count].name[end - p] = '\0';
        const char *block = strstr(end, "```text\n");
        if (!block) break;
        block += strlen("```text\n");
        const char *stop = strstr(block, "```");
        if (!stop) break;
        size_t n = 0;
        for (const char *q = block; q < stop;) {
            unsigned v;
            int used;
            if (sscanf(q, " %2x%n", &v, &used) != 1) break;
            if (n < sizeof out[count].bytes) out[count].bytes[n++] = (uint8_t)v;
            q += used;
            while (q < stop && (*q == ' ' || *q == '\n')) q++;
        }
        out[count].len = n;
        count++;
        p = stop;
    }
    return count;
}

static void documented_examples(const char *doc) {
    static example ex[MAX_EXAMPLES];
    int n = examples(doc, ex);
    CHECK(n >= 11, "only %d worked examples found", n);
    const char *kinds[] = {"Hello", "TrialStart", "State", "Command", "TrialEnd", "Shutdown", "Error", "Plan", "Reference", "ReferenceRequest", "TrialRequest"};
    for (size_t k = 0; k < sizeof kinds / sizeof kinds[0]; k++) {
        int seen = 0;
        for (int i = 0; i < n; i++) seen |= strcmp(ex[i].name, kinds[k]) == 0;
        CHECK(seen, "no worked example of %s", kinds[k]);
    }
    uint64_t key = qh_run_key(CONTROLLER, PLANT);
    int hellos = 0;
    for (int i = 0; i < n; i++) {
        qh_message m;
        qh_header h;
        qh_status s = qh_decode(ex[i].bytes, ex[i].len, &m, &h);
        CHECK(s == QH_OK, "example %d (%s): %s", i, ex[i].name, qh_status_name(s));
        if (s != QH_OK) continue;
        CHECK(strcmp(qh_kind_name(m.kind), ex[i].name) == 0, "example %d is labelled %s but decodes as %s", i, ex[i].name, qh_kind_name(m.kind));
        CHECK(h.version == QH_VERSION, "example %d: version %u", i, h.version);
        uint8_t again[QH_MAX_MESSAGE + 512];
        size_t len = qh_encode(&m, h.nonce, again, sizeof again);
        CHECK(len == ex[i].len && memcmp(again, ex[i].bytes, len) == 0, "example %d (%s) does not encode back to its bytes (%zu vs %zu)", i, ex[i].name, len, ex[i].len);
        uint64_t want = m.kind == QH_HELLO ? CONTROLLER : key;
        CHECK(h.nonce == want, "example %d (%s): nonce %016llx", i, ex[i].name, (unsigned long long)h.nonce);
        if (m.kind == QH_HELLO) {
            uint64_t expect = hellos == 0 ? CONTROLLER : PLANT;
            CHECK(m.u.hello.nonce == expect, "Hello %d carries %016llx", hellos, (unsigned long long)m.u.hello.nonce);
            hellos++;
        }
    }
    CHECK(hellos == 2, "%d Hellos", hellos);
    char sentence[80];
    snprintf(sentence, sizeof sentence, "it is %016llx, the key of the examples below", (unsigned long long)key);
    CHECK(strstr(doc, sentence) != NULL, "the documented run key is not %016llx", (unsigned long long)key);
}

static void refusals(void) {
    qh_message m, d;
    qh_header h;
    uint8_t b[QH_MAX_MESSAGE], bad[QH_MAX_MESSAGE];
    memset(&m, 0, sizeof m);
    m.kind = QH_COMMAND;
    m.trial = 1;
    m.step = 2;
    for (int i = 0; i < 4; i++) m.u.rotor_speed[i] = 100.0 + i;
    size_t n = qh_encode(&m, 5, b, sizeof b);
    CHECK(n == 64, "Command is %zu bytes", n);
    CHECK(qh_decode(b, n, &d, &h) == QH_OK && d.u.rotor_speed[3] == 103.0 && h.nonce == 5 && d.step == 2, "Command round trip");
    CHECK(qh_encode(&m, 5, b, 63) == 0, "a too small buffer is refused");
    CHECK(qh_decode(b, 10, &d, &h) == QH_SHORT, "short");
    CHECK(qh_decode(b, n - 1, &d, &h) == QH_BAD_LENGTH, "truncated payload");
    memcpy(bad, b, n);
    bad[0] = 'X';
    CHECK(qh_decode(bad, n, &d, &h) == QH_BAD_MAGIC, "magic");
    memcpy(bad, b, n);
    bad[2] = 3;
    CHECK(qh_decode(bad, n, &d, &h) == QH_BAD_VERSION && h.version == 3, "another version, named");
    CHECK(qh_decode(bad, 24, &d, &h) == QH_BAD_VERSION, "another version even when short");
    memcpy(bad, b, n);
    bad[3] = 42;
    CHECK(qh_decode(bad, n, &d, &h) == QH_BAD_KIND, "kind");
    memcpy(bad, b, n);
    double nan = 0.0;
    uint64_t nan_bits = 0x7ff8000000000000ULL;
    memcpy(&nan, &nan_bits, 8);
    qh_put_f64(bad + QH_HEADER + 16, nan);
    CHECK(qh_decode(bad, n, &d, &h) == QH_NOT_FINITE && d.bad_index == 2 && h.nonce == 5 && h.step == 2, "a NaN rotor speed, named with its header");

    /* An Error: the reason's UTF-8 checked; another frozen version read with its version. */
    memset(&m, 0, sizeof m);
    m.kind = QH_ERROR;
    m.u.error.code = 5;
    strcpy(m.u.error.reason, "the controller speaks protocol version 5, this plant 4");
    n = qh_encode(&m, 9, b, sizeof b);
    CHECK(qh_decode(b, n, &d, &h) == QH_OK && strcmp(d.u.error.reason, m.u.error.reason) == 0 && d.u.error.code == 5, "Error round trip");
    memcpy(bad, b, n);
    bad[2] = 5;
    CHECK(qh_decode(bad, n, &d, &h) == QH_OK && h.version == 5 && d.u.error.code == 5, "an Error of a later frozen version is read");
    bad[2] = 2;
    CHECK(qh_decode(bad, n, &d, &h) == QH_BAD_VERSION, "an Error of version 2 is not");
    memcpy(bad, b, n);
    bad[QH_HEADER + 3] = 0xff;
    CHECK(qh_decode(bad, n, &d, &h) == QH_BAD_REASON, "a reason that is not UTF-8");
    memcpy(bad, b, n);
    bad[QH_HEADER + 1] = 0x91;
    bad[QH_HEADER + 2] = 0x01; /* 401 */
    CHECK(qh_decode(bad, n, &d, &h) == QH_BAD_REASON, "a reason longer than 400");

    /* A Hello with another role. */
    memset(&m, 0, sizeof m);
    m.kind = QH_HELLO;
    m.u.hello.role = QH_ROLE_CONTROLLER;
    m.u.hello.nonce = 7;
    n = qh_encode(&m, 7, b, sizeof b);
    CHECK(n == 90, "Hello is %zu bytes", n);
    b[QH_HEADER] = 3;
    CHECK(qh_decode(b, n, &d, &h) == QH_BAD_ROLE, "role");
    strcpy(m.u.hello.name, "firmware 2.1");
    n = qh_encode(&m, 7, b, sizeof b);
    CHECK(n == 102 && qh_decode(b, n, &d, &h) == QH_OK && strcmp(d.u.hello.name, "firmware 2.1") == 0, "a Hello's name round trip");
    b[QH_HEADER + 58] = 0xff;
    CHECK(qh_decode(b, n, &d, &h) == QH_BAD_FIELD, "a name that is not UTF-8");

    /* Counts and flags out of their range. */
    memset(&m, 0, sizeof m);
    m.kind = QH_REFERENCE_CHUNK;
    m.u.reference.rows = 2;
    n = qh_encode(&m, 7, b, sizeof b);
    CHECK(n == QH_HEADER + 1 + 240, "Reference of 2 rows is %zu bytes", n);
    m.u.reference.rows = 4;
    CHECK(qh_encode(&m, 7, b, sizeof b) == 0, "a Reference of 4 rows is not encoded");
    memset(&m, 0, sizeof m);
    m.kind = QH_TRIAL_END;
    n = qh_encode(&m, 7, b, sizeof b);
    b[QH_HEADER + 65] = 2;
    CHECK(qh_decode(b, n, &d, &h) == QH_BAD_FIELD, "a TrialEnd's flag of 2");
    memset(&m, 0, sizeof m);
    m.kind = QH_TRIAL_REQUEST;
    CHECK(qh_encode(&m, 7, b, sizeof b) == QH_HEADER, "a TrialRequest without a trim is a header");
    m.u.trial_request.has_trim = 1;
    CHECK(qh_encode(&m, 7, b, sizeof b) == QH_HEADER + 72, "with one, 72 bytes more");
    CHECK(qh_run_key(1, 2) != qh_run_key(2, 1) && qh_run_key(1, 2) != 0, "run keys are of both nonces, in order");
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s docs/PROTOCOL.md\n", argv[0]);
        return 2;
    }
    char *doc = read_file(argv[1]);
    if (!doc) {
        fprintf(stderr, "%s: cannot read\n", argv[1]);
        return 2;
    }
    documented_examples(doc);
    refusals();
    free(doc);
    if (failures) {
        fprintf(stderr, "%d checks failed\n", failures);
        return 1;
    }
    printf("quadhil_protocol.h: every worked example and refusal checks out\n");
    return 0;
}
