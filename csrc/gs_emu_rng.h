/* GS_CDEF — the emulator's random numbers: CPython's `random.Random`, bit for bit.
 *
 * MT19937 (Matsumoto & Nishimura 1998) seeded like CPython's random.seed(int):
 * init_by_array over the 32-bit words of |seed|, least significant first. random() is
 * CPython's 53-bit double, gauss() its Box-Muller pair with the cached second value,
 * getrandbits(64) its two words, low word first. The C node engine (gs_emu.h) draws
 * the same numbers in the same order as the Python reference (the devices package), so one
 * seed gives the same frames on both paths.
 */
#ifndef GS_EMU_RNG_H
#define GS_EMU_RNG_H

#include <stddef.h>
#include <stdint.h>

#define GS_EMU_MT_N 624

typedef struct {
    uint32_t mt[GS_EMU_MT_N];      /* generator state */
    int32_t mti;                   /* next word of mt to temper */
    int32_t has_gauss;             /* 1: gauss_next holds the pair's second value */
    double gauss_next;             /* random.Random.gauss_next */
} gs_emu_rng_t;

/* Seed from the 32-bit words of |seed| (least significant first; one word 0 for 0). */
void gs_emu_rng_seed(gs_emu_rng_t *r, const uint32_t *key, size_t n_key);
uint32_t gs_emu_rng_u32(gs_emu_rng_t *r);
/* random.random(): [0, 1) with 53 random bits. */
double gs_emu_rng_random(gs_emu_rng_t *r);
/* random.gauss(mu, sigma). */
double gs_emu_rng_gauss(gs_emu_rng_t *r, double mu, double sigma);
/* random.getrandbits(64). */
uint64_t gs_emu_rng_bits64(gs_emu_rng_t *r);

#endif
