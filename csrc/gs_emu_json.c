/* Python's float repr in C; see gs_emu_json.h. */
#include "gs_emu_json.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef unsigned __int128 u128;

static const uint64_t POW10_64[20] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL,
    100000000ULL, 1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL,
    10000000000000ULL, 100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL,
    100000000000000000ULL, 1000000000000000000ULL, 10000000000000000000ULL};

static u128 pow10_128(int s)
{
    static u128 table[23];
    static int ready;
    if (!ready) {                  /* idempotent: a race writes the same values */
        u128 v = 1;
        for (int i = 0; i < 23; i++, v *= 10)
            table[i] = v;
        ready = 1;
    }
    return table[s];
}

/* Digits of the shortest repr: *digits (no trailing zeros) with the decimal point
 * after position *decpt (value = 0.DIGITS x 10^decpt). Returns the digit count, or 0
 * when x is outside the exact fast path. */
static int shortest_fast(double ax, char *digits, int *decpt)
{
    uint64_t bits;
    memcpy(&bits, &ax, sizeof bits);
    int be = (int)((bits >> 52) & 0x7FF);
    uint64_t frac = bits & ((1ULL << 52) - 1);
    if (be == 0 || frac == 0)
        return 0;                              /* subnormal, or a power of two */
    uint64_t m = frac | (1ULL << 52);
    int e = be - 1075;                         /* ax = m * 2^e */
    if (e >= 0 || ax < 1e-6)
        return 0;
    int k = -e;                                /* <= 72 here */
    /* leading digit's exponent from the binary one (may be one low: checked below) */
    int d = (int)floor((double)(be - 1023) * 0.30102999566398120);
    u128 P = 0, q = 0;
    int s = 0;
    for (int tries = 0; tries < 3; tries++) {
        s = 16 - d;
        if (s < 1 || s > 22)
            return 0;
        P = (u128)m * pow10_128(s);            /* < 2^127: ax * 10^s * 2^k, exact */
        q = P >> k;
        if (q < POW10_64[16])
            d--;
        else if (q >= POW10_64[17])
            d++;
        else
            break;
    }
    if (q < POW10_64[16] || q >= POW10_64[17])
        return 0;
    const u128 half_ulp = (u128)5 * pow10_128(s - 1);  /* 10^s / 2 in units of 2^-k */
    const u128 low = P & (((u128)1 << k) - 1);         /* P = q 2^k + low */
    for (int p = 15; p <= 17; p++) {
        uint64_t T = POW10_64[17 - p];
        u128 den = (u128)T << k;
        /* D = round(P / den), half to even: P / den = (q + low / 2^k) / T */
        uint64_t D = (uint64_t)q / T, rem = (uint64_t)q % T;
        u128 R = ((u128)rem << k) + low;                /* P - D den */
        if (2 * R > den || (2 * R == den && (D & 1)))
            D++;
        /* read back: |D * T * 2^k - P| against half an ulp (a tie goes to the even
         * mantissa, as strtod rounds) */
        u128 back = (u128)D * den;
        u128 diff = back > P ? back - P : P - back;
        if (diff > half_ulp || (diff == half_ulp && (m & 1)))
            continue;
        int dexp = d;                          /* D has p digits, or p + 1 if rounded up */
        uint64_t v = (uint64_t)D;
        if (v >= POW10_64[p]) {
            v /= 10;
            dexp++;
        }
        while (v % 10 == 0)
            v /= 10;
        int n = 1;
        while (n < 20 && v >= POW10_64[n])
            n++;
        static const char two[] = "00010203040506070809101112131415161718192021222324"
                                  "25262728293031323334353637383940414243444546474849"
                                  "50515253545556575859606162636465666768697071727374"
                                  "75767778798081828384858687888990919293949596979899";
        int i = n;
        while (v >= 100) {
            unsigned r = (unsigned)(v % 100);
            v /= 100;
            digits[--i] = two[2 * r + 1];
            digits[--i] = two[2 * r];
        }
        if (v >= 10) {
            digits[--i] = two[2 * v + 1];
            digits[--i] = two[2 * v];
        } else {
            digits[--i] = (char)('0' + v);
        }
        *decpt = dexp + 1;
        return n;
    }
    return 0;
}

/* The same digits by libc: the first precision whose %e reads back. */
static int shortest_slow(double ax, char *digits, int *decpt)
{
    char buf[40];
    for (int p = 1; p <= 17; p++) {
        snprintf(buf, sizeof buf, "%.*e", p - 1, ax);
        if (strtod(buf, NULL) != ax && p < 17)
            continue;
        int n = 0;
        const char *c = buf;
        for (; *c && *c != 'e'; c++)
            if (*c >= '0' && *c <= '9')
                digits[n++] = *c;
        int ex = atoi(c + 1);
        while (n > 1 && digits[n - 1] == '0')
            n--;
        *decpt = ex + 1;
        return n;
    }
    return 0;
}

size_t gs_emu_json_double(char *out, double x)
{
    if (!isfinite(x)) {
        memcpy(out, "null", 5);
        return 4;
    }
    char *o = out;
    if (signbit(x))
        *o++ = '-';
    double ax = fabs(x);
    if (ax == 0.0) {
        memcpy(o, "0.0", 4);
        return (size_t)(o - out) + 3;
    }
    char dg[24];
    int decpt = 0;
    int nd = shortest_fast(ax, dg, &decpt);
    if (nd == 0)
        nd = shortest_slow(ax, dg, &decpt);
    if (decpt <= -4 || decpt > 16) {           /* repr's exponent form */
        *o++ = dg[0];
        if (nd > 1) {
            *o++ = '.';
            memcpy(o, dg + 1, (size_t)nd - 1);
            o += nd - 1;
        }
        int ex = decpt - 1;
        *o++ = 'e';
        *o++ = ex < 0 ? '-' : '+';
        if (ex < 0)
            ex = -ex;
        o += sprintf(o, "%02d", ex);
    } else if (decpt <= 0) {
        *o++ = '0';
        *o++ = '.';
        for (int i = 0; i < -decpt; i++)
            *o++ = '0';
        memcpy(o, dg, (size_t)nd);
        o += nd;
    } else if (decpt >= nd) {
        memcpy(o, dg, (size_t)nd);
        o += nd;
        for (int i = 0; i < decpt - nd; i++)
            *o++ = '0';
        *o++ = '.';
        *o++ = '0';
    } else {
        memcpy(o, dg, (size_t)decpt);
        o += decpt;
        *o++ = '.';
        memcpy(o, dg + decpt, (size_t)(nd - decpt));
        o += nd - decpt;
    }
    *o = '\0';
    return (size_t)(o - out);
}

size_t gs_emu_json_int(char *out, int64_t v)
{
    char tmp[24];
    int n = 0;
    uint64_t u = v < 0 ? 0 - (uint64_t)v : (uint64_t)v;
    do {
        tmp[n++] = (char)('0' + u % 10);
        u /= 10;
    } while (u);
    size_t len = 0;
    if (v < 0)
        out[len++] = '-';
    while (n)
        out[len++] = tmp[--n];
    out[len] = '\0';
    return len;
}
