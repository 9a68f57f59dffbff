/*
 * quadhil_protocol.h: the quadhil lockstep protocol, version 4 (docs/PROTOCOL.md), as a
 * header-only C99 codec for firmware and other non-Rust controllers.
 *
 * No allocation, no I/O, no global state; byte order is handled byte by byte, so it works on
 * any host endianness. Floats are IEEE 754 binary64 (the host's double must be that, as it is
 * on every target with an FPU or a soft-float ABI worth using).
 *
 *   #define QH_PROTOCOL_IMPLEMENTATION   (in exactly one .c file, before the include)
 *   #include "quadhil_protocol.h"
 *
 * What it gives:
 *   qh_encode(&msg, nonce, buf, cap)      -> bytes written (0: buffer too small)
 *   qh_decode(buf, len, &msg, &header)    -> QH_OK or why not (qh_status), as the Rust decoder
 *   qh_run_key(controller, plant)         -> the key every message after the Hellos carries
 *   qh_status_name(status)                -> a short English name of a status
 *
 * The checks are the specification's: magic, version, kind, exact payload length, role,
 * reason length (at most 400) and UTF-8, every f64 finite. An Error of another protocol
 * version since 3 (the header and Error layout are frozen since then) decodes with
 * header.version saying which: a peer of another version tells us why it refuses us.
 *
 * Licence: MIT OR Apache-2.0, as the rest of quadhil.
 */
#ifndef QUADHIL_PROTOCOL_H
#define QUADHIL_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define QH_VERSION 4
#define QH_FROZEN_SINCE 3
#define QH_HEADER 32
#define QH_OUTPUTS 16 /* the plant's output record: x y z vx vy vz phi theta psi p q r w1..w4 */
#define QH_ROTORS 4
#define QH_MAX_REASON 400
#define QH_MAX_MESSAGE (QH_HEADER + 3 + QH_MAX_REASON)
#define QH_MAX_NAME 64      /* a Hello's name and version */
#define QH_REFERENCE 15     /* a reference row: position, velocity, acceleration, jerk (x y z), yaw and its 2 rates */
#define QH_CHUNK 3          /* rows in one Reference */
#define QH_TRIM 9           /* a TrialRequest's trim: phi theta p q r w1..w4 */

typedef enum {
    QH_HELLO = 1,
    QH_TRIAL_START = 2,
    QH_STATE = 3,
    QH_COMMAND = 4,
    QH_TRIAL_END = 5,
    QH_SHUTDOWN = 6,
    QH_ERROR = 7,
    QH_PLAN = 8,
    QH_REFERENCE_CHUNK = 9,
    QH_REFERENCE_REQUEST = 10,
    QH_TRIAL_REQUEST = 11
} qh_kind;

typedef enum { QH_ROLE_PLANT = 1, QH_ROLE_CONTROLLER = 2 } qh_role;

typedef enum {
    QH_OK = 0,
    QH_SHORT,       /* fewer bytes than a header */
    QH_BAD_MAGIC,   /* not a quadhil message */
    QH_BAD_VERSION, /* another protocol version (header.version says which) */
    QH_BAD_LENGTH,  /* the payload's length is not the kind's */
    QH_BAD_ROLE,    /* a Hello's role is neither plant nor controller */
    QH_NOT_FINITE,  /* a float is NaN or infinite (qh_message.bad_index says which) */
    QH_BAD_REASON,  /* an Error's reason is too long or not UTF-8 */
    QH_BAD_KIND,    /* an unknown kind */
    QH_BAD_FIELD    /* a count, flag or verdict byte out of its range, or a name not UTF-8 */
} qh_status;

/* The header fields, as read (also on most failures: what a refusal needs to answer). */
typedef struct {
    uint8_t version;
    uint8_t kind;
    uint32_t trial;
    uint64_t step;
    uint64_t time_ns;
    uint64_t nonce;
} qh_header;

typedef struct {
    qh_kind kind;
    uint32_t trial;
    uint64_t step;
    uint64_t time_ns; /* State only (step x step_ns); 0 in the others */
    union {
        struct {
            qh_role role;
            uint8_t digest[32]; /* all zero: any scenario */
            uint64_t step_ns;   /* 0: any */
            uint64_t steps;     /* 0: any */
            uint64_t nonce;     /* the sender's own, fresh for this run */
            uint8_t name_length;
            char name[QH_MAX_NAME + 1]; /* NUL-terminated: who says Hello, and its version */
        } hello;
        double start[QH_OUTPUTS]; /* TrialStart: where the plant really starts the trial */
        struct {
            double truth[QH_OUTPUTS];
            double measured[QH_OUTPUTS]; /* all a controller may use */
        } state;
        double rotor_speed[QH_ROTORS]; /* Command [rad/s] */
        struct {
            uint8_t code; /* the sender's exit code */
            uint16_t length;
            char reason[QH_MAX_REASON + 1]; /* NUL-terminated copy of the UTF-8 reason */
        } error;
        struct {
            double max_abs[4]; /* x y z [m], yaw [rad] */
            double rms[4];
            uint8_t so_far;  /* 0 converged, 1 not converged, 2 diverging */
            uint8_t another; /* 1: another trial follows; 0: the plant's Shutdown does */
        } trial_end;
        struct {
            uint32_t trials, first_trial;
            double epsilon; /* 0: no stop rule */
            uint64_t reference_rows;
            double start[QH_OUTPUTS];
            double tilt, rate, rotor_speed; /* the trim's limits */
        } plan;
        struct {
            uint8_t rows; /* 1..QH_CHUNK, from header step on */
            double row[QH_CHUNK][QH_REFERENCE];
        } reference;
        struct {
            uint8_t has_trim; /* 0: the plan's start as it is */
            double trim[QH_TRIM];
        } trial_request;
    } u;
    int bad_index; /* QH_NOT_FINITE: which float of the payload */
} qh_message;

size_t qh_encode(const qh_message *m, uint64_t nonce, uint8_t *out, size_t cap);
qh_status qh_decode(const uint8_t *bytes, size_t len, qh_message *m, qh_header *h);
uint64_t qh_run_key(uint64_t controller_nonce, uint64_t plant_nonce);
const char *qh_status_name(qh_status s);
const char *qh_kind_name(int kind);

#ifdef QH_PROTOCOL_IMPLEMENTATION

#include <string.h>

static void qh_put_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static void qh_put_u64(uint8_t *p, uint64_t v) {
    for (int i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static uint32_t qh_get_u32(const uint8_t *p) {
    uint32_t v = 0;
    for (int i = 3; i >= 0; i--) v = (v << 8) | p[i];
    return v;
}
static uint64_t qh_get_u64(const uint8_t *p) {
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) v = (v << 8) | p[i];
    return v;
}
static void qh_put_f64(uint8_t *p, double x) {
    uint64_t bits;
    memcpy(&bits, &x, 8);
    qh_put_u64(p, bits);
}
static double qh_get_f64(const uint8_t *p) {
    uint64_t bits = qh_get_u64(p);
    double x;
    memcpy(&x, &bits, 8);
    return x;
}
/* NaN or infinite: all exponent bits set (no <math.h> needed, no -ffast-math surprises). */
static int qh_finite(double x) {
    uint64_t bits;
    memcpy(&bits, &x, 8);
    return ((bits >> 52) & 0x7ff) != 0x7ff;
}

/* The byte length of a kind's payload with the counts it says (a Hello's name, a Reference's
   rows, whether a TrialRequest has a trim); -1 for Error (its own length field) or unknown. */
static long qh_payload_len(int kind, size_t name, size_t rows, int trim) {
    switch (kind) {
    case QH_HELLO: return (long)(58 + name);
    case QH_TRIAL_START: return 8 * QH_OUTPUTS;
    case QH_STATE: return 16 * QH_OUTPUTS;
    case QH_COMMAND: return 8 * QH_ROTORS;
    case QH_TRIAL_END: return 8 * 8 + 2;
    case QH_PLAN: return 4 + 4 + 8 + 8 + 8 * QH_OUTPUTS + 3 * 8;
    case QH_REFERENCE_CHUNK: return (long)(1 + 8 * QH_REFERENCE * rows);
    case QH_TRIAL_REQUEST: return trim ? 8 * QH_TRIM : 0;
    case QH_SHUTDOWN:
    case QH_REFERENCE_REQUEST: return 0;
    default: return -1;
    }
}

/* Whether the n bytes are well-formed UTF-8 (no overlongs, no surrogates, at most U+10FFFF). */
static int qh_utf8(const uint8_t *s, size_t n) {
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        size_t k;
        uint32_t cp;
        if (c < 0x80) {
            i++;
            continue;
        } else if ((c & 0xe0) == 0xc0) {
            k = 1;
            cp = c & 0x1f;
        } else if ((c & 0xf0) == 0xe0) {
            k = 2;
            cp = c & 0x0f;
        } else if ((c & 0xf8) == 0xf0) {
            k = 3;
            cp = c & 0x07;
        } else {
            return 0;
        }
        for (size_t j = 1; j <= k; j++) {
            if (i + j >= n || (s[i + j] & 0xc0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + j] & 0x3f);
        }
        if ((k == 1 && cp < 0x80) || (k == 2 && cp < 0x800) || (k == 3 && cp < 0x10000)) return 0;
        if (cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return 0;
        i += k + 1;
    }
    return 1;
}

size_t qh_encode(const qh_message *m, uint64_t nonce, uint8_t *out, size_t cap) {
    size_t name = m->kind == QH_HELLO ? strlen(m->u.hello.name) : 0;
    if (name > QH_MAX_NAME) name = QH_MAX_NAME;
    while (name > 0 && ((uint8_t)m->u.hello.name[name] & 0xc0) == 0x80) name--;
    if (m->kind == QH_REFERENCE_CHUNK && (m->u.reference.rows < 1 || m->u.reference.rows > QH_CHUNK)) return 0;
    long body = qh_payload_len((int)m->kind, name, m->kind == QH_REFERENCE_CHUNK ? m->u.reference.rows : 0,
                               m->kind == QH_TRIAL_REQUEST && m->u.trial_request.has_trim);
    size_t reason = 0;
    if (m->kind == QH_ERROR) {
        size_t full = strlen(m->u.error.reason);
        reason = full > QH_MAX_REASON ? QH_MAX_REASON : full;
        /* Never cut inside a UTF-8 sequence: back off while the first byte left out continues one. */
        while (reason > 0 && reason < full && ((uint8_t)m->u.error.reason[reason] & 0xc0) == 0x80) reason--;
        body = (long)(3 + reason);
    }
    if (body < 0 || cap < QH_HEADER + (size_t)body) return 0;
    out[0] = 'Q';
    out[1] = 'H';
    out[2] = QH_VERSION;
    out[3] = (uint8_t)m->kind;
    qh_put_u32(out + 4, m->trial);
    qh_put_u64(out + 8, m->step);
    qh_put_u64(out + 16, m->kind == QH_STATE ? m->time_ns : 0);
    qh_put_u64(out + 24, nonce);
    uint8_t *p = out + QH_HEADER;
    switch (m->kind) {
    case QH_HELLO:
        p[0] = (uint8_t)m->u.hello.role;
        memcpy(p + 1, m->u.hello.digest, 32);
        qh_put_u64(p + 33, m->u.hello.step_ns);
        qh_put_u64(p + 41, m->u.hello.steps);
        qh_put_u64(p + 49, m->u.hello.nonce);
        p[57] = (uint8_t)name;
        memcpy(p + 58, m->u.hello.name, name);
        break;
    case QH_TRIAL_END:
        for (int i = 0; i < 4; i++) {
            qh_put_f64(p + 8 * i, m->u.trial_end.max_abs[i]);
            qh_put_f64(p + 32 + 8 * i, m->u.trial_end.rms[i]);
        }
        p[64] = m->u.trial_end.so_far;
        p[65] = m->u.trial_end.another;
        break;
    case QH_PLAN:
        qh_put_u32(p, m->u.plan.trials);
        qh_put_u32(p + 4, m->u.plan.first_trial);
        qh_put_f64(p + 8, m->u.plan.epsilon);
        qh_put_u64(p + 16, m->u.plan.reference_rows);
        for (int i = 0; i < QH_OUTPUTS; i++) qh_put_f64(p + 24 + 8 * i, m->u.plan.start[i]);
        qh_put_f64(p + 152, m->u.plan.tilt);
        qh_put_f64(p + 160, m->u.plan.rate);
        qh_put_f64(p + 168, m->u.plan.rotor_speed);
        break;
    case QH_REFERENCE_CHUNK:
        p[0] = m->u.reference.rows;
        for (int r = 0; r < m->u.reference.rows; r++)
            for (int i = 0; i < QH_REFERENCE; i++) qh_put_f64(p + 1 + 8 * (QH_REFERENCE * r + i), m->u.reference.row[r][i]);
        break;
    case QH_TRIAL_REQUEST:
        if (m->u.trial_request.has_trim)
            for (int i = 0; i < QH_TRIM; i++) qh_put_f64(p + 8 * i, m->u.trial_request.trim[i]);
        break;
    case QH_TRIAL_START:
        for (int i = 0; i < QH_OUTPUTS; i++) qh_put_f64(p + 8 * i, m->u.start[i]);
        break;
    case QH_STATE:
        for (int i = 0; i < QH_OUTPUTS; i++) {
            qh_put_f64(p + 8 * i, m->u.state.truth[i]);
            qh_put_f64(p + 8 * (QH_OUTPUTS + i), m->u.state.measured[i]);
        }
        break;
    case QH_COMMAND:
        for (int i = 0; i < QH_ROTORS; i++) qh_put_f64(p + 8 * i, m->u.rotor_speed[i]);
        break;
    case QH_ERROR:
        p[0] = m->u.error.code;
        p[1] = (uint8_t)(reason & 0xff);
        p[2] = (uint8_t)(reason >> 8);
        memcpy(p + 3, m->u.error.reason, reason);
        break;
    case QH_SHUTDOWN:
    case QH_REFERENCE_REQUEST:
        break;
    }
    return QH_HEADER + (size_t)body;
}

static qh_status qh_floats(const uint8_t *p, double *v, int n, qh_message *m) {
    for (int i = 0; i < n; i++) {
        v[i] = qh_get_f64(p + 8 * i);
        if (!qh_finite(v[i])) {
            m->bad_index = i;
            return QH_NOT_FINITE;
        }
    }
    return QH_OK;
}

qh_status qh_decode(const uint8_t *bytes, size_t len, qh_message *m, qh_header *h) {
    memset(m, 0, sizeof *m);
    memset(h, 0, sizeof *h);
    m->bad_index = -1;
    if (len < 3) return QH_SHORT;
    if (bytes[0] != 'Q' || bytes[1] != 'H') return QH_BAD_MAGIC;
    h->version = bytes[2];
    /* Before the length: a peer of another version hears that, whatever it sent. */
    int frozen_error = len >= QH_HEADER && bytes[3] == QH_ERROR && bytes[2] >= QH_FROZEN_SINCE;
    if (bytes[2] != QH_VERSION && !frozen_error) return QH_BAD_VERSION;
    if (len < QH_HEADER) return QH_SHORT;
    h->kind = bytes[3];
    h->trial = qh_get_u32(bytes + 4);
    h->step = qh_get_u64(bytes + 8);
    h->time_ns = qh_get_u64(bytes + 16);
    h->nonce = qh_get_u64(bytes + 24);
    m->kind = (qh_kind)h->kind;
    m->trial = h->trial;
    m->step = h->step;
    m->time_ns = h->time_ns;
    const uint8_t *p = bytes + QH_HEADER;
    size_t body = len - QH_HEADER;
    if (h->kind == QH_ERROR) {
        if (body < 3) return QH_BAD_LENGTH;
        size_t n = (size_t)p[1] | ((size_t)p[2] << 8);
        if (n > QH_MAX_REASON) return QH_BAD_REASON;
        if (body != 3 + n) return QH_BAD_LENGTH;
        if (!qh_utf8(p + 3, n)) return QH_BAD_REASON;
        m->u.error.code = p[0];
        m->u.error.length = (uint16_t)n;
        memcpy(m->u.error.reason, p + 3, n);
        m->u.error.reason[n] = '\0';
        return QH_OK;
    }
    size_t name = h->kind == QH_HELLO && body > 57 ? p[57] : 0;
    size_t rows = h->kind == QH_REFERENCE_CHUNK && body > 0 ? p[0] : 0;
    long want = qh_payload_len(h->kind, name, rows, body > 0);
    if (want < 0) return QH_BAD_KIND;
    if (body != (size_t)want) return QH_BAD_LENGTH;
    switch (h->kind) {
    case QH_HELLO:
        if (p[0] != QH_ROLE_PLANT && p[0] != QH_ROLE_CONTROLLER) return QH_BAD_ROLE;
        if (name > QH_MAX_NAME || !qh_utf8(p + 58, name)) return QH_BAD_FIELD;
        m->u.hello.role = (qh_role)p[0];
        memcpy(m->u.hello.digest, p + 1, 32);
        m->u.hello.step_ns = qh_get_u64(p + 33);
        m->u.hello.steps = qh_get_u64(p + 41);
        m->u.hello.nonce = qh_get_u64(p + 49);
        m->u.hello.name_length = (uint8_t)name;
        memcpy(m->u.hello.name, p + 58, name);
        m->u.hello.name[name] = '\0';
        return QH_OK;
    case QH_TRIAL_END: {
        qh_status s = qh_floats(p, m->u.trial_end.max_abs, 4, m);
        if (s == QH_OK) s = qh_floats(p + 32, m->u.trial_end.rms, 4, m);
        if (s != QH_OK) return s;
        if (p[64] > 2 || p[65] > 1) return QH_BAD_FIELD;
        m->u.trial_end.so_far = p[64];
        m->u.trial_end.another = p[65];
        return QH_OK;
    }
    case QH_PLAN: {
        m->u.plan.trials = qh_get_u32(p);
        m->u.plan.first_trial = qh_get_u32(p + 4);
        m->u.plan.reference_rows = qh_get_u64(p + 16);
        qh_status s = qh_floats(p + 8, &m->u.plan.epsilon, 1, m);
        if (s == QH_OK) s = qh_floats(p + 24, m->u.plan.start, QH_OUTPUTS, m);
        if (s == QH_OK) s = qh_floats(p + 152, &m->u.plan.tilt, 1, m);
        if (s == QH_OK) s = qh_floats(p + 160, &m->u.plan.rate, 1, m);
        if (s == QH_OK) s = qh_floats(p + 168, &m->u.plan.rotor_speed, 1, m);
        return s;
    }
    case QH_REFERENCE_CHUNK:
        if (rows < 1 || rows > QH_CHUNK) return QH_BAD_FIELD;
        m->u.reference.rows = (uint8_t)rows;
        for (size_t r = 0; r < rows; r++) {
            qh_status s = qh_floats(p + 1 + 8 * QH_REFERENCE * r, m->u.reference.row[r], QH_REFERENCE, m);
            if (s != QH_OK) return s;
        }
        return QH_OK;
    case QH_TRIAL_REQUEST:
        m->u.trial_request.has_trim = body > 0;
        return body > 0 ? qh_floats(p, m->u.trial_request.trim, QH_TRIM, m) : QH_OK;
    case QH_TRIAL_START: return qh_floats(p, m->u.start, QH_OUTPUTS, m);
    case QH_STATE: {
        qh_status s = qh_floats(p, m->u.state.truth, QH_OUTPUTS, m);
        if (s != QH_OK) return s;
        s = qh_floats(p + 8 * QH_OUTPUTS, m->u.state.measured, QH_OUTPUTS, m);
        if (s != QH_OK) m->bad_index += QH_OUTPUTS;
        return s;
    }
    case QH_COMMAND: return qh_floats(p, m->u.rotor_speed, QH_ROTORS, m);
    default: return QH_OK; /* Shutdown, ReferenceRequest: no payload */
    }
}

/* SHA-256 (FIPS 180-4), just enough for the run key. */
typedef struct {
    uint32_t h[8];
    uint8_t block[64];
    size_t fill;
    uint64_t bits;
} qh_sha256;

static uint32_t qh_rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

static void qh_sha256_block(qh_sha256 *s, const uint8_t *b) {
    static const uint32_t k[64] = {
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
        0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
        0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
        0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
        0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
        0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
        0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
    uint32_t w[64];
    for (int i = 0; i < 16; i++)
        w[i] = ((uint32_t)b[4 * i] << 24) | ((uint32_t)b[4 * i + 1] << 16) | ((uint32_t)b[4 * i + 2] << 8) | b[4 * i + 3];
    for (int i = 16; i < 64; i++) {
        uint32_t s0 = qh_rotr(w[i - 15], 7) ^ qh_rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = qh_rotr(w[i - 2], 17) ^ qh_rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = s->h[0], bb = s->h[1], c = s->h[2], d = s->h[3], e = s->h[4], f = s->h[5], g = s->h[6], h = s->h[7];
    for (int i = 0; i < 64; i++) {
        uint32_t t1 = h + (qh_rotr(e, 6) ^ qh_rotr(e, 11) ^ qh_rotr(e, 25)) + ((e & f) ^ (~e & g)) + k[i] + w[i];
        uint32_t t2 = (qh_rotr(a, 2) ^ qh_rotr(a, 13) ^ qh_rotr(a, 22)) + ((a & bb) ^ (a & c) ^ (bb & c));
        h = g;
        g = f;
        f = e;
        e = d + t1;
        d = c;
        c = bb;
        bb = a;
        a = t1 + t2;
    }
    s->h[0] += a;
    s->h[1] += bb;
    s->h[2] += c;
    s->h[3] += d;
    s->h[4] += e;
    s->h[5] += f;
    s->h[6] += g;
    s->h[7] += h;
}

static void qh_sha256_init(qh_sha256 *s) {
    static const uint32_t h0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(s->h, h0, sizeof h0);
    s->fill = 0;
    s->bits = 0;
}

static void qh_sha256_update(qh_sha256 *s, const uint8_t *p, size_t n) {
    for (size_t i = 0; i < n; i++) {
        s->block[s->fill++] = p[i];
        s->bits += 8;
        if (s->fill == 64) {
            qh_sha256_block(s, s->block);
            s->fill = 0;
        }
    }
}

static void qh_sha256_final(qh_sha256 *s, uint8_t out[32]) {
    uint64_t bits = s->bits;
    uint8_t pad = 0x80, zero = 0, len[8];
    qh_sha256_update(s, &pad, 1);
    while (s->fill != 56) qh_sha256_update(s, &zero, 1);
    for (int i = 0; i < 8; i++) len[i] = (uint8_t)(bits >> (56 - 8 * i));
    qh_sha256_update(s, len, 8);
    for (int i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(s->h[i] >> 24);
        out[4 * i + 1] = (uint8_t)(s->h[i] >> 16);
        out[4 * i + 2] = (uint8_t)(s->h[i] >> 8);
        out[4 * i + 3] = (uint8_t)s->h[i];
    }
}

uint64_t qh_run_key(uint64_t controller_nonce, uint64_t plant_nonce) {
    static const char tag[] = "quadhil run key";
    uint8_t c[8], p[8], d[32];
    qh_put_u64(c, controller_nonce);
    qh_put_u64(p, plant_nonce);
    qh_sha256 s;
    qh_sha256_init(&s);
    qh_sha256_update(&s, (const uint8_t *)tag, sizeof tag - 1);
    qh_sha256_update(&s, c, 8);
    qh_sha256_update(&s, p, 8);
    qh_sha256_final(&s, d);
    uint64_t key = qh_get_u64(d);
    return key == 0 ? 1 : key;
}

const char *qh_status_name(qh_status s) {
    switch (s) {
    case QH_OK: return "ok";
    case QH_SHORT: return "shorter than a header";
    case QH_BAD_MAGIC: return "bad magic: not a quadhil message";
    case QH_BAD_VERSION: return "another protocol version";
    case QH_BAD_LENGTH: return "payload length is not the kind's";
    case QH_BAD_ROLE: return "Hello with an unknown role";
    case QH_NOT_FINITE: return "a float is not finite";
    case QH_BAD_REASON: return "Error reason too long or not UTF-8";
    case QH_BAD_KIND: return "unknown message kind";
    case QH_BAD_FIELD: return "a count, flag or verdict out of range, or a name not UTF-8";
    }
    return "?";
}

const char *qh_kind_name(int kind) {
    switch (kind) {
    case QH_HELLO: return "Hello";
    case QH_TRIAL_START: return "TrialStart";
    case QH_STATE: return "State";
    case QH_COMMAND: return "Command";
    case QH_TRIAL_END: return "TrialEnd";
    case QH_SHUTDOWN: return "Shutdown";
    case QH_ERROR: return "Error";
    case QH_PLAN: return "Plan";
    case QH_REFERENCE_CHUNK: return "Reference";
    case QH_REFERENCE_REQUEST: return "ReferenceRequest";
    case QH_TRIAL_REQUEST: return "TrialRequest";
    }
    return "?";
}

#endif /* QH_PROTOCOL_IMPLEMENTATION */
#endif /* QUADHIL_PROTOCOL_H */
