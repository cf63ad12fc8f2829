/* Linker script for the STM32F405/407 (the cube's STM32F4-Discovery is an F407VG).
 *
 * Memory (RM0090 Rev 19, section 2.3 "Memory map"; STM32F405xx/407xx datasheet, table 2):
 *   FLASH  1 MB   at 0x08000000 (sectors 0-11)
 *   SRAM   128 KB at 0x20000000 (SRAM1 112 KB + SRAM2 16 KB, contiguous)
 *   CCM    64 KB  at 0x10000000 (core-coupled, D-bus only: data and stack, no DMA, no code)
 * QEMU's netduinoplus2 maps the same flash and SRAM bases (hw/arm/stm32f405_soc.c).
 * .data/.bss and the stack live in SRAM; a `.ccm` NOLOAD section is provided for
 * buffers the firmware places there explicitly (not zeroed by startup.c).
 */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

/* Full-descending stack from the top of SRAM; the linker checks that this much is free. */
_estack = ORIGIN(SRAM) + LENGTH(SRAM);
_min_stack_size = 0x2000;

SECTIONS
{
    .isr_vector :
    {
        . = ALIGN(4);
        KEEP(*(.isr_vector))
        . = ALIGN(4);
    } > FLASH

    .text :
    {
        . = ALIGN(4);
        *(.text .text.*)
        *(.rodata .rodata.*)
        *(.glue_7) *(.glue_7t)
        KEEP(*(.init)) KEEP(*(.fini))
        . = ALIGN(4);
    } > FLASH

    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
    .ARM.exidx :
    {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > FLASH

    .init_array :
    {
        __init_array_start = .;
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array))
        __init_array_end = .;
    } > FLASH

    _sidata = LOADADDR(.data);
    .data :
    {
        . = ALIGN(4);
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > SRAM AT > FLASH

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > SRAM

    .ccm (NOLOAD) :
    {
        . = ALIGN(4);
        *(.ccm .ccm.*)
        . = ALIGN(4);
    } > CCM

    /* newlib's sbrk (if ever linked) grows from here; the firmware itself uses no heap */
    end = _ebss;
    _end = _ebss;

    ASSERT(_ebss + _min_stack_size <= _estack, "SRAM overflow: .data + .bss leave no stack")

    /DISCARD/ : { *(.note.GNU-stack) }
}
