// ARM semihosting (BKPT 0xAB) for output and exit under QEMU; integers only, no printf.
#pragma once

#include <stdint.h>

namespace avc {
namespace semihost {

inline int call(int op, const void* arg) {
    register int r0 __asm("r0") = op;
    register const void* r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

inline void write(const char* text) { call(0x04, text); }  // SYS_WRITE0

inline void write_u64(uint64_t v) {
    char buf[24];
    int i = 23;
    buf[i] = 0;
    do {
        buf[--i] = static_cast<char>('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    write(buf + i);
}

[[noreturn]] inline void exit(int code) {
    // SYS_EXIT_EXTENDED with ADP_Stopped_ApplicationExit and the exit code.
    const uint32_t block[2] = {0x20026u, static_cast<uint32_t>(code)};
    call(0x20, block);
    for (;;) {
    }
}

}  // namespace semihost
}  // namespace avc
