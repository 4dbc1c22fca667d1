/* Bare-metal start-up of the Cortex-M4 test driver (cpp/embedded/ci_cross.sh): the vector
 * table, a reset handler that turns the FPU on, copies .data and clears .bss, semihosting
 * for stdio (the host's files stand in for the external flash), then the driver's main
 * (stream_driver.c, compiled with -Dmain=star_driver_main) on the file names given as
 * STAR_BLOB, STAR_CASES, STAR_OUT. Linker script: mps2_an386.ld. */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t _sidata, _sdata, _edata, __bss_start__, __bss_end__, _estack;
extern void initialise_monitor_handles(void);
int star_driver_main(int argc, char **argv);
void star_board_reset(void);
void star_board_fault(void);

/* -nostartfiles drops crti.o / crtn.o: newlib's init / fini arrays call these */
void _init(void);
void _fini(void);
void _init(void) {
}
void _fini(void) {
}

void star_board_fault(void) {
    exit(99);
}

__attribute__((section(".vectors"), used)) static void (*const star_vectors[16])(void) = {
    (void (*)(void))(&_estack), star_board_reset, star_board_fault, star_board_fault,
    star_board_fault,           star_board_fault, star_board_fault};

void star_board_reset(void) {
    static char prog[] = "stream_driver", blob[] = STAR_BLOB, cases[] = STAR_CASES,
                out[] = STAR_OUT;
    char *argv[] = {prog, blob, cases, out, 0};
    uint32_t *s = &_sidata, *d = &_sdata;
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10, CP11 full access */
    __asm volatile("dsb\n\tisb");
    while (d < &_edata) *d++ = *s++;
    for (d = &__bss_start__; d < &__bss_end__;) *d++ = 0u;
    initialise_monitor_handles();
    exit(star_driver_main(4, argv));
}
