/* pulpnn_bench.c -- one conv tile through our kernel and through PULP-NN's, same L1 data, same
 * 8 cores, on GVSoC gap8_revc (bench/bench_gvsoc.py --pulp-nn writes pulpnn_cases.h and runs
 * it). Prints per case "D2D C <case> <our cycles> <pulp-nn cycles> <our instructions> <our out hex>
 * <pulp-nn out hex>"; cycles are core 0's over the second of two identical team forks (the first
 * warms the instruction cache; a fork's end waits for the slowest core), our instructions those
 * of the core that retired the most in that fork. */
#include <stdint.h>
#include <string.h>

#include "d2d_gvsoc.h"
#include "d2d_kernels.h"
#include "d2d_runtime.h"
#include "pulp_nn_kernels.h"
#include "pulpnn_cases.h"

typedef struct {
    const bench_case_t *c;
    const uint8_t *in;
    const int8_t *w;
    int32_t *kappa, *lambda;
    uint8_t *out, *im2col;
    d2d_requant_t rq;
} run_t;

static void ours(void *arg)
{
    const run_t *r = (const run_t *)arg;
    if (r->c->pointwise)
        d2d_conv1x1_u8_s8(&r->c->g, r->in, r->w, &r->rq, r->out, d2d_core_id(), d2d_n_cores());
    else if (r->c->g.in_c == 1) /* the kernel codegen picks for one input channel (kernel_select.py) */
        d2d_conv2d_c1_u8_s8(&r->c->g, r->in, r->w, &r->rq, r->out, d2d_core_id(), d2d_n_cores());
    else
        d2d_conv2d_u8_s8(&r->c->g, r->in, r->w, &r->rq, r->out, d2d_core_id(), d2d_n_cores());
}

static void pulpnn(void *arg)
{
    const run_t *r = (const run_t *)arg;
    const d2d_tile_geom_t *g = &r->c->g;
    (r->c->pointwise ? pulp_nn_pointwise_Ho_parallel : pulp_nn_conv_Ho_parallel)(
        r->in, r->im2col, NULL, r->out, r->w, r->kappa, r->lambda, 1, (uint16_t)r->c->shift, g->in_w, g->in_h,
        g->in_c, g->out_w, g->out_h, g->out_c, g->kw, g->kh, g->pad_top, g->pad_bottom, g->pad_left, g->pad_right,
        g->sw, g->sh, 1, 1);
}

static void hex(const uint8_t *p, uint32_t n)
{
    static const char digits[] = "0123456789abcdef";
    char b[2];
    d2d_print(" ");
    for (uint32_t i = 0; i < n; i++) {
        b[0] = digits[p[i] >> 4];
        b[1] = digits[p[i] & 15u];
        d2d_gvsoc_write(b, 2);
    }
}

int d2d_gvsoc_main(void)
{
    d2d_runtime_init();
    if (d2d_l1_init(D2D_L1_HEAP_BYTES) != 0)
        return 1;
    for (int k = 0; k < N_CASES; k++) {
        const bench_case_t *c = &cases[k];
        const d2d_tile_geom_t *g = &c->g;
        uint32_t in_b = (uint32_t)g->in_h * g->in_w * g->in_c, w_b = (uint32_t)g->out_c * g->kh * g->kw * g->in_c;
        uint32_t out_b = (uint32_t)g->out_h * g->out_w * g->out_c, col_b = 2u * 8u * g->in_c * g->kh * g->kw;
        uint32_t total = D2D_ALIGN4(in_b) + D2D_ALIGN4(w_b) + 8u * g->out_c + 2u * D2D_ALIGN4(out_b) + D2D_ALIGN4(col_b);
        uint8_t *l1 = (uint8_t *)d2d_l1_alloc(total);
        run_t r;
        uint32_t t0, t_ours, t_pulp, instr_ours = 0;
        if (l1 == NULL)
            return 1;
        r.c = c;
        r.in = l1;
        r.w = (const int8_t *)(l1 + D2D_ALIGN4(in_b));
        r.kappa = (int32_t *)(void *)(l1 + D2D_ALIGN4(in_b) + D2D_ALIGN4(w_b));
        r.lambda = r.kappa + g->out_c;
        r.out = (uint8_t *)(r.lambda + g->out_c);
        r.im2col = r.out + 2u * D2D_ALIGN4(out_b);
        memcpy(l1, c->in, in_b);
        memcpy((void *)r.w, c->w, w_b);
        memcpy(r.kappa, c->kappa, 4u * g->out_c);
        memcpy(r.lambda, c->lambda, 4u * g->out_c);
        r.rq.kappa = r.kappa;
        r.rq.lambda = r.lambda;
        r.rq.shift = c->shift;
        r.rq.lo = 0;
        r.rq.hi = 255;
        d2d_team_fork(8, ours, &r); /* once to warm the instruction cache, then timed */
        d2d_gvsoc_core_perf_reset();
        t0 = d2d_perf_read();
        d2d_team_fork(8, ours, &r);
        t_ours = d2d_perf_read() - t0;
        for (int i = 0; i < 8; i++)
            if (d2d_gvsoc_core_perf(i).instr > instr_ours)
                instr_ours = d2d_gvsoc_core_perf(i).instr;
        r.out += D2D_ALIGN4(out_b);
        d2d_team_fork(8, pulpnn, &r);
        t0 = d2d_perf_read();
        d2d_team_fork(8, pulpnn, &r);
        t_pulp = d2d_perf_read() - t0;
        d2d_print("D2D C %d %u %u %u", k, t_ours, t_pulp, instr_ours);
        hex(r.out - D2D_ALIGN4(out_b), out_b);
        hex(r.out, out_b);
        d2d_print("\n");
        d2d_l1_free(l1, total);
    }
    d2d_print("D2D END %d\n", N_CASES);
    return 0;
}
