/* Start-up code for the STM32F405/407 (Cortex-M4F): vector table and reset handler.
 *
 * Reset_Handler copies .data from flash to SRAM, zeroes .bss, grants full access to the
 * FPU (CPACR CP10/CP11, ARM v7-M ARM B3.2.20; Cortex-M4 TRM r0p1 section 7.1.1: the FPU
 * is disabled at reset), then calls main() and hands its return value to hal_exit().
 * Faults print their name through hal_debug_print and exit with a distinct status, so a
 * crash under QEMU ends the run instead of hanging it.
 */
#include <stdint.h>

#include "hal.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void) __attribute__((noreturn));
void Default_Handler(void) __attribute__((noreturn));
void HardFault_Handler(void) __attribute__((noreturn));

#define CPACR (*(volatile uint32_t *)0xE000ED88u)
#define CPACR_CP10_CP11_FULL (0xFu << 20)

/* Exit statuses of a fault (distinct from main's 0/1). */
#define EXIT_HARDFAULT 0xF1
#define EXIT_OTHER_FAULT 0xF2

void Reset_Handler(void)
{
    /* volatile: keeps GCC from turning the loops into memcpy/memset calls that would run
     * before .data exists (and, in principle, use the not yet enabled FPU) */
    volatile uint32_t *src = &_sidata;
    volatile uint32_t *dst = &_sdata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    CPACR |= CPACR_CP10_CP11_FULL;
    __asm__ volatile("dsb\n\tisb" ::: "memory"); /* the next instruction may use the FPU */
    hal_exit(main());
}

void HardFault_Handler(void)
{
    hal_debug_print("FAULT hardfault\n");
    hal_exit(EXIT_HARDFAULT);
}

void Default_Handler(void)
{
    hal_debug_print("FAULT unexpected exception\n");
    hal_exit(EXIT_OTHER_FAULT);
}

typedef void (*vector_t)(void);

/* Cortex-M4 system exceptions (ARM v7-M ARM B1.5.2); no peripheral interrupt is used,
 * so the table stops after SysTick (an interrupt enabled by mistake then faults). */
__attribute__((section(".isr_vector"), used))
const vector_t cubex_vector_table[16] = {
    (vector_t)(uintptr_t)&_estack, /* initial main stack pointer */
    Reset_Handler,
    Default_Handler,   /* NMI */
    HardFault_Handler, /* HardFault */
    Default_Handler,   /* MemManage */
    Default_Handler,   /* BusFault */
    Default_Handler,   /* UsageFault */
    0, 0, 0, 0,        /* reserved */
    Default_Handler,   /* SVCall */
    Default_Handler,   /* DebugMonitor */
    0,                 /* reserved */
    Default_Handler,   /* PendSV */
    Default_Handler,   /* SysTick */
};
