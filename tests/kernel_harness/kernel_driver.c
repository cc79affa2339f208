/* kernel_driver.c -- runs gap8_runtime kernels on cases written by tests/test_kernels.py.
 *
 * usage: kernel_driver CASES OUT
 * CASES is a sequence of records, all integers little-endian int32:
 *   magic 0x6b326432, kernel id (KERNELS below), n_cores, 24 parameters (meaning per kernel,
 *   see run_kernel), byte lengths of in0, in1, w, then the element counts of kappa and lambda
 *   (int32 each), the lut length, the output length, the offset (elements) of the tile's first
 *   weight row / kappa / lambda inside those arrays; then the arrays in that order.
 * Every array lives in its own heap block of exactly its size, so ASan flags any read or write
 * outside it. Each kernel runs through d2d_team_fork (every core id in turn). For n_cores > 1 it
 * also runs each core id alone on outputs pre-filled with 0x00 and with 0xff, to count bytes
 * written by no core, or by several that wrote different values (the kernels promise complete
 * outputs; a byte two cores both write, as the 4x4 path's overlapping last block of a row
 * does, must get the same value from each).
 * OUT receives, per case: int32 coverage violations, then the output bytes.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "d2d_kernels.h"
#include "d2d_runtime.h"

#define CASE_MAGIC 0x6b326432
#define N_PARAMS 24

typedef struct {
    int32_t kernel, n_cores, prm[N_PARAMS];
    int32_t n_in0, n_in1, n_w, n_kappa, n_lambda, n_lut, n_out, w_off, kl_off;
    uint8_t *in0, *in1, *lut, *out;
    int8_t *w;
    int32_t *kappa, *lambda;
    int only_core; /* -1: the whole fork; else run just this core id */
} case_t;

static void die(const char *what)
{
    fprintf(stderr, "kernel_driver: %s\n", what);
    exit(3);
}

static int32_t read_i32(FILE *f)
{
    uint8_t b[4];
    if (fread(b, 1, 4, f) != 4)
        die("truncated case file");
    return (int32_t)((uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24);
}

static void *read_block(FILE *f, int32_t bytes)
{
    void *p = malloc(bytes > 0 ? (size_t)bytes : 1u);
    if (p == NULL)
        die("out of memory");
    if (bytes > 0 && fread(p, 1, (size_t)bytes, f) != (size_t)bytes)
        die("truncated case data");
    return p;
}

static int32_t *read_i32_block(FILE *f, int32_t n)
{
    int32_t *p = (int32_t *)malloc(n > 0 ? (size_t)n * 4u : 4u);
    if (p == NULL)
        die("out of memory");
    for (int32_t i = 0; i < n; i++)
        p[i] = read_i32(f);
    return p;
}

/* conv-like parameters: prm[0..13] = geometry, prm[14] shift, prm[15] lo, prm[16] hi */
static d2d_tile_geom_t geom_of(const case_t *c)
{
    d2d_tile_geom_t g;
    g.in_h = (uint16_t)c->prm[0]; g.in_w = (uint16_t)c->prm[1]; g.in_c = (uint16_t)c->prm[2];
    g.out_h = (uint16_t)c->prm[3]; g.out_w = (uint16_t)c->prm[4]; g.out_c = (uint16_t)c->prm[5];
    g.kh = (uint8_t)c->prm[6]; g.kw = (uint8_t)c->prm[7]; g.sh = (uint8_t)c->prm[8]; g.sw = (uint8_t)c->prm[9];
    g.pad_top = (uint8_t)c->prm[10]; g.pad_left = (uint8_t)c->prm[11];
    g.pad_bottom = (uint8_t)c->prm[12]; g.pad_right = (uint8_t)c->prm[13];
    return g;
}

static void run_kernel(const case_t *c, int core, int n)
{
    const d2d_tile_geom_t g = geom_of(c);
    const int32_t K = (int32_t)g.kh * g.kw * (c->kernel == 6 || c->kernel == 7 ? 1 : g.in_c);
    d2d_requant_t rq;
    rq.kappa = c->kappa + c->kl_off;
    rq.lambda = c->lambda + c->kl_off;
    rq.shift = c->prm[14];
    rq.lo = c->prm[15];
    rq.hi = c->prm[16];
    switch (c->kernel) {
    case 0: d2d_conv2d_u8_s8(&g, c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 1: d2d_conv2d_s8_s8(&g, (const int8_t *)c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 2: d2d_conv1x1_u8_s8(&g, c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 3: d2d_conv1x1_s8_s8(&g, (const int8_t *)c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 4: d2d_conv2d_c1_u8_s8(&g, c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 5: d2d_conv2d_c1_s8_s8(&g, (const int8_t *)c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 6: d2d_dwconv2d_u8_s8(&g, c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 7: d2d_dwconv2d_s8_s8(&g, (const int8_t *)c->in0, c->w + (size_t)c->w_off * K, &rq, c->out, core, n); break;
    case 8: d2d_maxpool_u8(&g, c->in0, c->out, core, n); break;
    case 9: d2d_maxpool_s8(&g, (const int8_t *)c->in0, (int8_t *)c->out, core, n); break;
    case 10: d2d_avgpool_u8(&g, c->in0, &rq, c->out, core, n); break;
    case 11: d2d_avgpool_s8(&g, (const int8_t *)c->in0, &rq, c->out, core, n); break;
    case 12: case 13: case 14: case 15: {
        /* prm[0] n, prm[1] kappa0, prm[2] kappa1, prm[3] lambda, prm[4] shift, prm[5..6] lo/hi */
        d2d_add_params_t p;
        const uint32_t len = (uint32_t)c->prm[0];
        p.kappa0 = c->prm[1]; p.kappa1 = c->prm[2]; p.lambda = c->prm[3];
        p.shift = c->prm[4]; p.lo = c->prm[5]; p.hi = c->prm[6];
        if (c->kernel == 12) d2d_add_u8_u8(c->in0, c->in1, c->out, len, &p, core, n);
        if (c->kernel == 13) d2d_add_u8_s8(c->in0, (const int8_t *)c->in1, c->out, len, &p, core, n);
        if (c->kernel == 14) d2d_add_s8_u8((const int8_t *)c->in0, c->in1, c->out, len, &p, core, n);
        if (c->kernel == 15) d2d_add_s8_s8((const int8_t *)c->in0, (const int8_t *)c->in1, c->out, len, &p, core, n);
        break;
    }
    case 16: case 17: {
        /* prm[0] in_n, prm[1] out_c, prm[14..16] shift/lo/hi */
        const int8_t *w = c->w + (size_t)c->w_off * (size_t)c->prm[0];
        if (c->kernel == 16)
            d2d_linear_u8_s8(c->in0, (uint32_t)c->prm[0], w, &rq, (uint32_t)c->prm[1], c->out, core, n);
        else
            d2d_linear_s8_s8((const int8_t *)c->in0, (uint32_t)c->prm[0], w, &rq, (uint32_t)c->prm[1], c->out, core, n);
        break;
    }
    case 18: {
        /* prm[0] h, prm[1] w, prm[2] d_max_mm, prm[3] cell_px; the per-core sums in a heap
         * block of exactly n_cores entries (ASan), kept across the fork's core ids */
        static d2d_decode_sums_t *sums;
        int32_t res[4];
        if (core == 0) {
            free(sums);
            sums = (d2d_decode_sums_t *)calloc((size_t)n, sizeof *sums);
            if (sums == NULL)
                die("out of memory");
        }
        d2d_decode_s8((const int8_t *)c->in0, (uint32_t)c->prm[0], (uint32_t)c->prm[1], c->lut, c->prm[2],
                      c->prm[3], sums, res, core, n);
        if (core == n - 1)
            memcpy(c->out, res, sizeof res);
        break;
    }
    default:
        die("unknown kernel id");
    }
}

static void fork_entry(void *arg)
{
    const case_t *c = (const case_t *)arg;
    if (c->only_core < 0 || c->only_core == d2d_core_id())
        run_kernel(c, d2d_core_id(), d2d_n_cores());
}

/* bytes written by no core, or by several with different values (each core alone, two fill
 * patterns) */
static int32_t coverage_violations(case_t *c)
{
    uint8_t *count = (uint8_t *)calloc((size_t)c->n_out + 1, 1);
    uint8_t *value = (uint8_t *)calloc((size_t)c->n_out + 1, 1);
    uint8_t *saved = c->out;
    int32_t bad = 0;
    c->out = (uint8_t *)malloc((size_t)c->n_out + 1);
    for (int core = 0; core < c->n_cores; core++) {
        uint8_t *changed = (uint8_t *)calloc((size_t)c->n_out + 1, 1);
        uint8_t *wrote = (uint8_t *)calloc((size_t)c->n_out + 1, 1);
        for (int fill = 0; fill < 2; fill++) {
            memset(c->out, fill ? 0xff : 0x00, (size_t)c->n_out);
            c->only_core = core;
            d2d_team_fork(c->n_cores, fork_entry, c);
            for (int32_t i = 0; i < c->n_out; i++) {
                if (c->out[i] != (fill ? 0xff : 0x00)) {
                    changed[i] = 1;
                    wrote[i] = c->out[i];
                }
            }
        }
        for (int32_t i = 0; i < c->n_out; i++) {
            if (!changed[i])
                continue;
            if (count[i] > 0 && value[i] != wrote[i])
                bad++; /* two cores, two values */
            value[i] = wrote[i];
            count[i] = (uint8_t)(count[i] < 255 ? count[i] + 1 : 255);
        }
        free(changed);
        free(wrote);
    }
    for (int32_t i = 0; i < c->n_out; i++)
        bad += count[i] == 0;
    free(c->out);
    free(count);
    free(value);
    c->out = saved;
    c->only_core = -1;
    return bad;
}

int main(int argc, char **argv)
{
    FILE *fin, *fout;
    if (argc != 3)
        die("usage: kernel_driver CASES OUT");
    fin = fopen(argv[1], "rb");
    fout = fopen(argv[2], "wb");
    if (fin == NULL || fout == NULL)
        die("cannot open the case or output file");
    d2d_runtime_init();
    for (;;) {
        case_t c;
        uint8_t b;
        int32_t bad = 0;
        if (fread(&b, 1, 1, fin) != 1)
            break;
        ungetc(b, fin);
        if (read_i32(fin) != CASE_MAGIC)
            die("bad case magic");
        c.kernel = read_i32(fin);
        c.n_cores = read_i32(fin);
        for (int i = 0; i < N_PARAMS; i++)
            c.prm[i] = read_i32(fin);
        c.n_in0 = read_i32(fin); c.n_in1 = read_i32(fin); c.n_w = read_i32(fin);
        c.n_kappa = read_i32(fin); c.n_lambda = read_i32(fin); c.n_lut = read_i32(fin);
        c.n_out = read_i32(fin); c.w_off = read_i32(fin); c.kl_off = read_i32(fin);
        c.in0 = (uint8_t *)read_block(fin, c.n_in0);
        c.in1 = (uint8_t *)read_block(fin, c.n_in1);
        c.w = (int8_t *)read_block(fin, c.n_w);
        c.kappa = read_i32_block(fin, c.n_kappa);
        c.lambda = read_i32_block(fin, c.n_lambda);
        c.lut = (uint8_t *)read_block(fin, c.n_lut);
        c.out = (uint8_t *)malloc(c.n_out > 0 ? (size_t)c.n_out : 1u);
        if (c.out == NULL)
            die("out of memory");
        if (c.n_cores > 1 && c.kernel != 18)
            bad = coverage_violations(&c);
        memset(c.out, 0x5a, (size_t)c.n_out);
        c.only_core = -1;
        d2d_team_fork(c.n_cores, fork_entry, &c);
        {
            const uint8_t v[4] = {(uint8_t)bad, (uint8_t)(bad >> 8), (uint8_t)(bad >> 16), (uint8_t)(bad >> 24)};
            fwrite(v, 1, 4, fout);
            fwrite(c.out, 1, (size_t)c.n_out, fout);
        }
        free(c.in0); free(c.in1); free(c.w); free(c.kappa); free(c.lambda); free(c.lut); free(c.out);
    }
    fclose(fin);
    if (fclose(fout) != 0)
        die("cannot write the output file");
    return 0;
}
