/*
 * bcryptprimitives.dll for running nxt-learn.exe under Wine 8.0.
 *
 * Rust's standard library on Windows asks bcryptprimitives.dll for ProcessPrng (random bytes
 * for HashMap keys and the like). Wine 8.0 has no such DLL, so every Rust program stops at
 * load time with STATUS_DLL_NOT_FOUND (c0000135). Put this DLL next to the .exe and Wine
 * loads it instead. The bytes come from RtlGenRandom, which Wine does provide (advapi32's
 * SystemFunction036). Not for real Windows, which has the real DLL.
 *
 * Build: x86_64-w64-mingw32-gcc -shared -O2 -o bcryptprimitives.dll processprng-shim.c -ladvapi32
 */
#include <windows.h>

/* RtlGenRandom's exported name; the SDK declares it only under a macro in ntsecapi.h. */
BOOLEAN WINAPI SystemFunction036(PVOID buffer, ULONG length);

/* Same contract as the real one: fill `len` bytes, return TRUE (the real one never fails). */
__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T len)
{
    while (len > 0) {
        ULONG chunk = len > 0x10000000 ? 0x10000000 : (ULONG)len;
        if (!SystemFunction036(data, chunk))
            return FALSE;
        data += chunk;
        len -= chunk;
    }
    return TRUE;
}
