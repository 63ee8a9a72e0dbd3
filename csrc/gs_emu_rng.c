/* MT19937 as CPython's _randommodule.c uses it; see gs_emu_rng.h. */
#include "gs_emu_rng.h"

#include <math.h>

#define MT_M 397
#define MATRIX_A 0x9908b0dfU
#define UPPER_MASK 0x80000000U
#define LOWER_MASK 0x7fffffffU

static void init_genrand(gs_emu_rng_t *r, uint32_t s)
{
    r->mt[0] = s;
    for (int i = 1; i < GS_EMU_MT_N; i++)
        r->mt[i] = 1812433253U * (r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) + (uint32_t)i;
    r->mti = GS_EMU_MT_N;
}

void gs_emu_rng_seed(gs_emu_rng_t *r, const uint32_t *key, size_t n_key)
{
    static const uint32_t zero = 0;
    if (n_key == 0) {
        key = &zero;
        n_key = 1;
    }
    init_genrand(r, 19650218U);
    size_t i = 1, j = 0;
    for (size_t k = (GS_EMU_MT_N > n_key ? GS_EMU_MT_N : n_key); k; k--) {
        r->mt[i] = (r->mt[i] ^ ((r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) * 1664525U)) + key[j] +
                   (uint32_t)j;
        i++;
        j++;
        if (i >= GS_EMU_MT_N) {
            r->mt[0] = r->mt[GS_EMU_MT_N - 1];
            i = 1;
        }
        if (j >= n_key)
            j = 0;
    }
    for (size_t k = GS_EMU_MT_N - 1; k; k--) {
        r->mt[i] = (r->mt[i] ^ ((r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) * 1566083941U)) -
                   (uint32_t)i;
        i++;
        if (i >= GS_EMU_MT_N) {
            r->mt[0] = r->mt[GS_EMU_MT_N - 1];
            i = 1;
        }
    }
    r->mt[0] = 0x80000000U;
    r->has_gauss = 0;
    r->gauss_next = 0.0;
}

uint32_t gs_emu_rng_u32(gs_emu_rng_t *r)
{
    static const uint32_t mag01[2] = {0x0U, MATRIX_A};
    uint32_t y;
    if (r->mti >= GS_EMU_MT_N) {
        int kk;
        for (kk = 0; kk < GS_EMU_MT_N - MT_M; kk++) {
            y = (r->mt[kk] & UPPER_MASK) | (r->mt[kk + 1] & LOWER_MASK);
            r->mt[kk] = r->mt[kk + MT_M] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        for (; kk < GS_EMU_MT_N - 1; kk++) {
            y = (r->mt[kk] & UPPER_MASK) | (r->mt[kk + 1] & LOWER_MASK);
            r->mt[kk] = r->mt[kk + (MT_M - GS_EMU_MT_N)] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        y = (r->mt[GS_EMU_MT_N - 1] & UPPER_MASK) | (r->mt[0] & LOWER_MASK);
        r->mt[GS_EMU_MT_N - 1] = r->mt[MT_M - 1] ^ (y >> 1) ^ mag01[y & 0x1U];
        r->mti = 0;
    }
    y = r->mt[r->mti++];
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    y ^= (y >> 18);
    return y;
}

double gs_emu_rng_random(gs_emu_rng_t *r)
{
    uint32_t a = gs_emu_rng_u32(r) >> 5, b = gs_emu_rng_u32(r) >> 6;
    return ((double)a * 67108864.0 + (double)b) * (1.0 / 9007199254740992.0);
}

double gs_emu_rng_gauss(gs_emu_rng_t *r, double mu, double sigma)
{
    double z;
    if (r->has_gauss) {
        z = r->gauss_next;
        r->has_gauss = 0;
    } else {
        const double two_pi = 6.283185307179586;   /* math.tau */
        double x2pi = gs_emu_rng_random(r) * two_pi;
        double g2rad = sqrt(-2.0 * log(1.0 - gs_emu_rng_random(r)));
        z = cos(x2pi) * g2rad;
        r->gauss_next = sin(x2pi) * g2rad;
        r->has_gauss = 1;
    }
    return mu + z * sigma;
}

uint64_t gs_emu_rng_bits64(gs_emu_rng_t *r)
{
    uint64_t lo = gs_emu_rng_u32(r);
    uint64_t hi = gs_emu_rng_u32(r);
    return lo | hi << 32;
}
