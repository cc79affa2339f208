/* bench_layers.c -- rv32 instruction counts of the kernels on the FCNN's six conv shapes.
 *
 * Each layer runs as ONE full-layer tile on 1 core with deterministic pseudo-random data
 * (weights -127..127, inputs 0..255, kappa/lambda/shift inside the quantizer's int32 bound and
 * centred like a ReLU layer's: many outputs clamp to 0, counted per layer), then the decode of the
 * 20x20x3 head output. Prints one line per kernel call: "layer <name> <kernel> macs <n> instr
 * <n> check <hash of the output> clamped_low_pct <n>" (minstret around the call only), then
 * "done". Built and parsed by bench/bench_kernels.py.
 */
#include <stdint.h>
#include <stdio.h>

#include "d2d_kernels.h"
#include "d2d_runtime.h"

typedef void (*conv_fn)(const d2d_tile_geom_t *, const uint8_t *, const int8_t *,
                        const d2d_requant_t *, void *, int, int);

typedef struct {
    const char *name, *kernel;
    conv_fn fn;
    uint16_t in_hw, in_c, out_hw, out_c;
    uint8_t k, s, pad;
    int32_t lo, hi;
} bench_layer_t;

static const bench_layer_t LAYERS[] = {
    {"conv1", "d2d_conv2d_c1_u8_s8", d2d_conv2d_c1_u8_s8, 160, 1, 160, 8, 3, 1, 1, 0, 255},
    {"conv2", "d2d_conv2d_u8_s8", d2d_conv2d_u8_s8, 160, 8, 80, 8, 3, 2, 1, 0, 255},
    {"conv3", "d2d_conv2d_u8_s8", d2d_conv2d_u8_s8, 80, 8, 40, 16, 3, 2, 1, 0, 255},
    {"conv4", "d2d_conv2d_u8_s8", d2d_conv2d_u8_s8, 40, 16, 20, 32, 3, 2, 1, 0, 255},
    {"conv5", "d2d_conv1x1_u8_s8", d2d_conv1x1_u8_s8, 20, 32, 20, 32, 1, 1, 0, 0, 255},
    {"head", "d2d_conv1x1_u8_s8", d2d_conv1x1_u8_s8, 20, 32, 20, 3, 1, 1, 0, -128, 127},
};

#define MAX_ACT (160 * 160 * 8)
static uint8_t act_in[MAX_ACT], act_out[MAX_ACT];
static int8_t weights[32 * 3 * 3 * 32];
static int32_t kappa[32], lambda[32];
static uint32_t rng_state = 0x2545f491u;

static uint32_t rng(void)
{
    rng_state = rng_state * 1664525u + 1013904223u;
    return rng_state >> 8;
}

/* kappa, lambda, shift for channel sums of |w| (what the quantizer guarantees: no overflow) */
static int32_t make_requant(const bench_layer_t *L, int32_t k_len)
{
    const int32_t shift = 16;
    for (int32_t c = 0; c < L->out_c; c++) {
        int32_t sum_abs = 0;
        for (int32_t i = 0; i < k_len; i++) {
            const int32_t v = weights[c * k_len + i];
            sum_abs += v < 0 ? -v : v;
        }
        /* |kappa*acc| <= kappa * 255 * sum|w| ~ 2^16 * 400: outputs spread over 0..255 */
        kappa[c] = (int32_t)((400u << 16) / (255u * (uint32_t)(sum_abs + 1))) + 1;
        lambda[c] = (int32_t)(rng() % 20000u) - 10000 + (1 << (shift - 1));
    }
    return shift;
}

int main(void)
{
    d2d_runtime_init();
    for (unsigned li = 0; li < sizeof LAYERS / sizeof LAYERS[0]; li++) {
        const bench_layer_t *L = &LAYERS[li];
        const int32_t k_len = L->k * L->k * L->in_c;
        const d2d_tile_geom_t g = {L->in_hw, L->in_hw, L->in_c, L->out_hw, L->out_hw, L->out_c,
                                   L->k, L->k, L->s, L->s, L->pad, L->pad, L->pad, L->pad};
        d2d_requant_t rq;
        for (int32_t i = 0; i < L->in_hw * L->in_hw * L->in_c; i++)
            act_in[i] = (uint8_t)rng();
        for (int32_t i = 0; i < L->out_c * k_len; i++)
            weights[i] = (int8_t)((int32_t)(rng() % 255u) - 127);
        rq.kappa = kappa;
        rq.lambda = lambda;
        rq.shift = make_requant(L, k_len);
        rq.lo = L->lo;
        rq.hi = L->hi;
        {
            const uint32_t t0 = d2d_perf_read();
            L->fn(&g, act_in, weights, &rq, act_out, 0, 1);
            const uint32_t t1 = d2d_perf_read();
            const uint32_t macs = (uint32_t)L->out_hw * L->out_hw * L->out_c * (uint32_t)k_len;
            const int32_t n_out = L->out_hw * L->out_hw * L->out_c;
            uint32_t check = 0, at_lo = 0;
            for (int32_t i = 0; i < n_out; i++) {
                check = check * 31u + act_out[i];
                at_lo += act_out[i] == (uint8_t)L->lo;
            }
            d2d_print("layer %s %s macs %lu instr %lu check %08lx clamped_low_pct %lu\n", L->name, L->kernel,
                      (unsigned long)macs, (unsigned long)(t1 - t0), (unsigned long)check,
                      (unsigned long)(100u * at_lo / (uint32_t)n_out));
        }
    }
    {
        /* the head's int8 output (last layer's act_out, 20x20x3) through the sigmoid tables */
        static uint8_t lut[3 * 256];
        d2d_decode_sums_t sums[1];
        int32_t res[4];
        for (int32_t i = 0; i < 3 * 256; i++)
            lut[i] = (uint8_t)rng();
        {
            const uint32_t t0 = d2d_perf_read();
            d2d_decode_s8((const int8_t *)act_out, 20, 20, lut, 5000, 8, sums, res, 0, 1);
            const uint32_t t1 = d2d_perf_read();
            d2d_print("layer decode d2d_decode_s8 macs 0 instr %lu check %08lx\n", (unsigned long)(t1 - t0),
                      (unsigned long)((uint32_t)res[0] ^ (uint32_t)res[1] ^ (uint32_t)res[2] ^ (uint32_t)res[3]));
        }
    }
    d2d_print("done\n");
    return 0;
}
