/* CMSIS-NN side of experiments/cmsis_nn/measure.py: one actor (cmsis_net.h, written by the
 * script: int8 weights, int64 biases, per-tensor multipliers and shifts) run with
 * CMSIS-NN's arm_fully_connected_s16 per layer and arm_nn_activation_s16 (tanh) after the
 * hidden ones, on a bare-metal Cortex-M under QEMU. cmsis_bench (one inference) is counted
 * the way cpp/embedded/count_insns.py counts star_bench, after the same 202-instruction
 * loop star_calib; then every input of CMSIS_X is run and its outputs printed, for the
 * script to check its NumPy emulation against the real kernels. Start-up: board_m4.c. */
#include <stdio.h>

#include "arm_nnfunctions.h"
#include "cmsis_net.h"

int star_driver_main(int argc, char **argv);
void star_calib(void);
void cmsis_bench(const int16_t *x, int16_t *y);

__attribute__((naked, noinline)) void star_calib(void) {
    __asm volatile(
        "movs r3, #100\n"
        "1: subs r3, r3, #1\n"
        "bne 1b\n"
        "bx lr\n");
}

/* One layer: y = requantize(W x + b), then tanh in place where the layer has it. */
static void cmsis_layer(const cmsis_layer_t *L, const int16_t *x, int16_t *y) {
    cmsis_nn_context ctx = {0, 0};
    cmsis_nn_fc_params fc = {0, 0, 0, {-32768, 32767}};
    cmsis_nn_per_tensor_quant_params q;
    cmsis_nn_dims in_d = {1, 1, 1, 0}, f_d = {0, 1, 1, 0}, b_d = {1, 1, 1, 0},
                  o_d = {1, 1, 1, 0};
    q.multiplier = L->multiplier;
    q.shift = L->shift;
    in_d.c = L->in;
    f_d.n = L->in;
    f_d.c = L->out;
    b_d.c = L->out;
    o_d.c = L->out;
    (void)arm_fully_connected_s16(&ctx, &fc, &q, &in_d, x, &f_d, L->w, &b_d, L->b, &o_d, y);
    if (L->tanh) (void)arm_nn_activation_s16(y, y, L->out, 0, ARM_TANH);
}

__attribute__((noinline)) void cmsis_bench(const int16_t *x, int16_t *y) {
    int16_t buf[2][CMSIS_MAX_WIDTH];
    const int16_t *cur = x;
    int l;
    for (l = 0; l < CMSIS_NUM_LAYERS; ++l) {
        int16_t *dst = (l + 1 == CMSIS_NUM_LAYERS) ? y : buf[l % 2];
        cmsis_layer(&cmsis_layers[l], cur, dst);
        cur = dst;
    }
}

int star_driver_main(int argc, char **argv) {
    static const int16_t xs[CMSIS_NUM_X][CMSIS_INPUT_DIM] = {CMSIS_X};
    int16_t y[CMSIS_OUTPUT_DIM];
    int i, j;
    (void)argc;
    (void)argv;
    star_calib();
    for (i = 0; i < CMSIS_NUM_X; ++i) {
        cmsis_bench(xs[i], y);
        printf("y");
        for (j = 0; j < CMSIS_OUTPUT_DIM; ++j) printf(" %d", (int)y[j]);
        printf("\n");
    }
    return 0;
}
