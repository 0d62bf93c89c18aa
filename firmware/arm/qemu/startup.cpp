// Bare-metal start-up for QEMU's mps2-an500: copy .data, clear .bss, enable the FPU,
// run static constructors, call main, report its result through semihosting.
#include <stdint.h>

#include "semihost.hpp"

extern "C" {
extern uint32_t __data_load, __data_start, __data_end, __bss_start, __bss_end, __stack_top;
extern void (*__init_array_start[])();
extern void (*__init_array_end[])();
int main();
void reset_handler();
void fault_handler();
}

__attribute__((section(".vectors"), used)) void* const vector_table[16] = {
    &__stack_top,
    reinterpret_cast<void*>(reset_handler),
    reinterpret_cast<void*>(fault_handler),  // NMI
    reinterpret_cast<void*>(fault_handler),  // HardFault
    reinterpret_cast<void*>(fault_handler),  // MemManage
    reinterpret_cast<void*>(fault_handler),  // BusFault
    reinterpret_cast<void*>(fault_handler),  // UsageFault
};

extern "C" void fault_handler() {
    avc::semihost::write("{\"error\": \"fault\"}\n");
    avc::semihost::exit(3);
}

extern "C" void reset_handler() {
    const uint32_t* src = &__data_load;
    for (uint32_t* dst = &__data_start; dst < &__data_end;) *dst++ = *src++;
    for (uint32_t* dst = &__bss_start; dst < &__bss_end;) *dst++ = 0;
    // CPACR: full access to CP10/CP11 (the FPU) before any floating-point instruction.
    *reinterpret_cast<volatile uint32_t*>(0xE000ED88u) |= 0xFu << 20;
    __asm volatile("dsb\n isb" ::: "memory");
    for (void (**ctor)() = __init_array_start; ctor < __init_array_end; ++ctor) (*ctor)();
    avc::semihost::exit(main());
}
