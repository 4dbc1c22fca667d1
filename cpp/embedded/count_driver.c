/* Instruction-count driver (cpp/embedded/count_insns.py): one int16 inference of the one
 * network of star_count.h (star export --pool P --partition I --header star_count.h), on a
 * bare-metal Cortex-M under QEMU. count_insns.py traces every executed instruction and
 * counts those from the entry of star_bench to its return, everything it calls included.
 * star_calib is a loop of known length (202 instructions) that checks the count first.
 * The input (STAR_COUNT_X: the int16 observation, comma-separated) is given with -D; the
 * outputs are printed by semihosting so that the script can check them against star._core.
 * Start-up: board_m4.c (compiled with -DSTAR_BLOB etc. set to anything). */
#include <stdio.h>

#include "star_count.h"

int star_driver_main(int argc, char **argv);
void star_calib(void);
void star_bench(const int16_t *x, int16_t *y);

/* movs + 100 x (subs, bne) + bx lr = 202 instructions. */
__attribute__((naked, noinline)) void star_calib(void) {
    __asm volatile(
        "movs r3, #100\n"
        "1: subs r3, r3, #1\n"
        "bne 1b\n"
        "bx lr\n");
}

/* What is counted: one call of the header's int16 inference. */
__attribute__((noinline)) void star_bench(const int16_t *x, int16_t *y) {
    (void)star_infer_q_net(0, x, y);
}

int star_driver_main(int argc, char **argv) {
    static const int16_t x[STAR_INPUT_DIM] = {STAR_COUNT_X};
    int16_t y[STAR_OUTPUT_DIM];
    int i;
    (void)argc;
    (void)argv;
    star_calib();
    star_bench(x, y);
    printf("y");
    for (i = 0; i < STAR_OUTPUT_DIM; ++i) printf(" %d", (int)y[i]);
    printf("\n");
    return 0;
}
