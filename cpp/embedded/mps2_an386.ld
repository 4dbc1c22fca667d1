/* The Cortex-M4 test board of cpp/embedded/ci_cross.sh: QEMU's mps2-an386, cut to the part
 * the issue names (1 MB of flash at 0, 64 KB of SRAM at 0x20000000), so that the linker
 * refuses a program that would not fit it. The stack is the top of the SRAM. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 1024K
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 64K
}
ENTRY(star_board_reset)
_estack = ORIGIN(RAM) + LENGTH(RAM);
_stack_size = 16K; /* reserved below _estack: the linker fails if data + heap reach it */

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text*)
        KEEP(*(.init))
        KEEP(*(.fini))
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH
    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
    .ARM.exidx : { __exidx_start = .; *(.ARM.exidx*) __exidx_end = .; } > FLASH
    .init_array : { __init_array_start = .; KEEP(*(.init_array*)) __init_array_end = .; } > FLASH
    .fini_array : { KEEP(*(.fini_array*)) } > FLASH
    .data :
    {
        . = ALIGN(4);
        _sdata = .;
        *(.data*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH
    _sidata = LOADADDR(.data);
    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        __bss_start__ = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(8);
        __bss_end__ = .;
    } > RAM
    end = .;
    _end = .;
    .stack_reserve (NOLOAD) : { . = . + _stack_size; } > RAM
}
