/* ProcessPrng, the one function of bcryptprimitives.dll that Rust's standard library imports
 * (for HashMap keys). Windows 10 and later ship the DLL; wine 8.0 (Debian 12's) does not, so
 * tests/fmpy/test_platforms.py puts this stand-in next to the master it runs under wine. It
 * fills the buffer from RtlGenRandom (advapi32's SystemFunction036), which wine has. Test
 * scaffolding only: it is never packaged into the FMU. */
#include <windows.h>

BOOLEAN WINAPI SystemFunction036(PVOID buffer, ULONG length);

__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T length) {
    while (length > 0) {
        ULONG chunk = length > 0x10000000 ? 0x10000000 : (ULONG)length;
        if (!SystemFunction036(data, chunk)) return FALSE;
        data += chunk;
        length -= chunk;
    }
    return TRUE;
}
