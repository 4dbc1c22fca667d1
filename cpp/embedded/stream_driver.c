/* Test driver of the streamed form (star export --pool P --header star_stream.h --blob B):
 * the same program on the host, under qemu-user (aarch64) and on a bare-metal Cortex-M
 * (semihosting: the blob is read from a host file, standing in for external flash).
 * tests/test_embedded.py and cpp/embedded/ci_cross.sh write the cases and compare the
 * answers with star._core.
 *
 * Usage: stream_driver BLOB CASES OUT
 *   CASES: u32 n, n targets (x, y, z double); u32 m, m inferences (i32 key, INPUT_DIM int16),
 *          sorted by key (one load per key, as one task loads one network)
 *   OUT:   n i32 keys (star_select_network), n i32 partitions (star_select_partition),
 *          m x (i32 status, OUTPUT_DIM int16)
 * Each network is loaded through the read callback into one static buffer of
 * STAR_NET_BUF_SIZE bytes (the SRAM a task needs). Prints a summary line. */
#include <stdio.h>
#include <string.h>

#include "star_stream.h"

static int16_t net_buf[(STAR_NET_BUF_SIZE + 1u) / 2u];

/* The read callback: ctx is the blob's FILE. */
static int read_blob(void *ctx, uint32_t offset, void *dst, uint32_t size) {
    FILE *f = (FILE *)ctx;
    if (fseek(f, (long)offset, SEEK_SET) != 0) return -1;
    return fread(dst, 1, size, f) == size ? 0 : -1;
}

static int get32(FILE *f, uint32_t *v) {
    return fread(v, sizeof *v, 1, f) == 1 ? 0 : -1;
}

int main(int argc, char **argv) {
    FILE *blob, *in, *out;
    uint32_t n, m, i;
    star_loaded_t net;
    int32_t loaded = -1, status = 0;
    long loads = 0;
    if (argc != 4) {
        fprintf(stderr, "usage: %s BLOB CASES OUT\n", argv[0]);
        return 2;
    }
    blob = fopen(argv[1], "rb");
    in = fopen(argv[2], "rb");
    out = fopen(argv[3], "wb");
    if (!blob || !in || !out) {
        fprintf(stderr, "cannot open the files\n");
        return 3;
    }
    if (get32(in, &n) != 0) return 4;
    for (i = 0; i < n; ++i) {
        double p[3];
        int32_t k[2];
        if (fread(p, sizeof p[0], 3, in) != 3) return 4;
        k[0] = (int32_t)star_select_network(p[0], p[1], p[2]);
        k[1] = (int32_t)star_select_partition(p[0], p[1], p[2]);
        if (fwrite(k, sizeof k[0], 2, out) != 2) return 5;
    }
    if (get32(in, &m) != 0) return 4;
    for (i = 0; i < m; ++i) {
        int32_t key;
        int16_t x[STAR_INPUT_DIM], y[STAR_OUTPUT_DIM];
        memset(y, 0, sizeof y);
        if (fread(&key, sizeof key, 1, in) != 1) return 4;
        if (fread(x, sizeof x[0], STAR_INPUT_DIM, in) != STAR_INPUT_DIM) return 4;
        if (key != loaded) {
            status =
                star_load_net((int)key, read_blob, blob, net_buf, (uint32_t)sizeof net_buf, &net);
            loaded = status == 0 ? key : -1;
            ++loads;
        }
        if (status == 0) star_infer_q_loaded(&net, x, y);
        if (fwrite(&status, sizeof status, 1, out) != 1) return 5;
        if (fwrite(y, sizeof y[0], STAR_OUTPUT_DIM, out) != STAR_OUTPUT_DIM) return 5;
    }
    fclose(out);
    fclose(in);
    fclose(blob);
    printf("stream_driver: %lu selections, %lu inferences, %ld loads, buffer %u bytes\n",
           (unsigned long)n, (unsigned long)m, loads, (unsigned)sizeof net_buf);
    return 0;
}
