/* A double as Python's repr writes it: the one formatter of the project's C code, included by
 * the native FMUs (fmi.c and params.c, for their messages) and by the runner's compiled loop
 * (src/formation_fmu/cosim/_steploop.c, for the CSV's numbers).  C99 and libc only; every
 * function is static inline, so each includer compiles its own copy and nothing is exported.
 *
 * float.__repr__ (PyOS_double_to_string(x, 'r', 0, Py_DTSF_ADD_DOT_0, NULL)) writes the
 * shortest digits that read back to the same double, the nearest to it among those, laid out
 * as "1.0", "0.0001", "1e-05", "1e+16", "-2.5", "nan", "-inf", "-0.0".
 *
 * repr_shortest finds those digits exactly with 128-bit integers for 2^-33 <= |x| < 2^51
 * (about 1.2e-10 to 2.3e15: nearly every number the models and the runner print): x = m 2^e
 * scaled by 10^k to X = x 10^k in [1e17, 1e19) is m 5^k / 2^s exactly, and so are the bounds of
 * the interval of reals that round to x (half an ulp each side, a quarter below a power of
 * two; included when m is even, as round-half-even reads them).  The integers in that interval
 * are [lo, hi]; the shortest digits are c 10^j in it with j largest, c the nearest to X (of two
 * equally near, the even one, as dtoa rounds its last digit).
 *
 * repr_fast writes zero, inf, nan and that range; for any other double it returns NULL and the
 * includer falls back: _steploop.c to PyOS_double_to_string (the reference), repr_real to the
 * shortest "%.*e" that strtod reads back (repr_printf).  Without 128-bit integers (a compiler
 * other than GCC or Clang on a 64-bit target) everything but zero, inf and nan falls back.
 * tests/test_output_format.py compares format_csv with repr on millions of doubles;
 * tests/test_native.py compares the FMUs' messages with the Python FMUs'. */
#ifndef SHORTEST_REPR_H
#define SHORTEST_REPR_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The longest repr of a double ("-2.2250738585072014e-308") and its NUL, with room to spare. */
#define REPR_SIZE 32

static const uint64_t REPR_P10[20] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL,
    100000000ULL, 1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL,
    10000000000000ULL, 100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL,
    100000000000000000ULL, 1000000000000000000ULL, 10000000000000000000ULL};

/* Decimal digits of x >= 1 (from its bit length: one table look-up, no loop, where the
 * compiler counts leading zeros). */
static inline int repr_ndigits(uint64_t x)
{
#if defined(__GNUC__)
    int t = ((64 - __builtin_clzll(x)) * 1233) >> 12;      /* 1233 / 4096 ~ log10 2 */
    return t - (x < REPR_P10[t]) + 1;
#else
    int n = 1;
    while (n < 20 && x >= REPR_P10[n])
        n++;
    return n;
#endif
}

/* x / 10^j, j small: divisions by the constant 10 (a multiplication each; a switch over the
 * divisors costs more in mispredicted jumps). */
static inline uint64_t repr_div_p10(uint64_t x, int j)
{
    while (j-- > 0)
        x /= 10;
    return x;
}

#if defined(__SIZEOF_INT128__)
#define REPR_EXACT 1
__extension__ typedef unsigned __int128 repr_u128;

static const uint64_t REPR_P5[28] = {
    1ULL, 5ULL, 25ULL, 125ULL, 625ULL, 3125ULL, 15625ULL, 78125ULL, 390625ULL, 1953125ULL,
    9765625ULL, 48828125ULL, 244140625ULL, 1220703125ULL, 6103515625ULL, 30517578125ULL,
    152587890625ULL, 762939453125ULL, 3814697265625ULL, 19073486328125ULL, 95367431640625ULL,
    476837158203125ULL, 2384185791015625ULL, 11920928955078125ULL, 59604644775390625ULL,
    298023223876953125ULL, 1490116119384765625ULL, 7450580596923828125ULL};

/* The shortest digits of |x| (2^-33 <= |x| < 2^51): *c_out (no trailing zero needed) and the
 * power of ten *p_out of its last digit (|x| ~ c 10^p).  Returns 0 when the exact path does
 * not apply (the caller falls back). */
static inline int repr_shortest(double x, uint64_t *c_out, int *p_out)
{
    uint64_t bits, m, lo, hi, c, step;
    int be, e, b, f, k, s, sh, j, even;
    repr_u128 M, Xi, Hu, Hl, L, U, unit;
    memcpy(&bits, &x, sizeof bits);
    be = (int)((bits >> 52) & 0x7FF);
    if (be == 0 || be == 0x7FF)
        return 0;                   /* zero, subnormal, inf, nan */
    m = (bits & ((1ULL << 52) - 1)) | (1ULL << 52);
    e = be - 1075;                  /* x = m 2^e */
    b = e + 52;                     /* 2^b <= x < 2^(b+1) */
    /* f = floor(b log10 2) (b in [-34, 57]); floor(log10 x) is f or f + 1 */
    f = (int)((b * 78913L) >> 18);
    k = 17 - f;
    if (k < 0 || k > 27)
        return 0;
    s = -(e + k);
    if (s < 0)
        return 0;
    even = (m & 1) == 0;
    {
        uint64_t p5 = REPR_P5[k];
        M = (repr_u128)m * p5;      /* X = M / 2^s exactly */
        Xi = M << 2;                /* units of 2^-(s+2) */
        Hu = (repr_u128)p5 << 1;    /* half an ulp */
        Hl = (m == (1ULL << 52) && be > 1) ? (repr_u128)p5 : Hu;
    }
    sh = s + 2;
    if (sh >= 127 - 64)
        return 0;
    L = Xi - Hl;
    U = Xi + Hu;
    unit = (repr_u128)1 << sh;
    if (even) {
        lo = (uint64_t)((L + unit - 1) >> sh);
        hi = (uint64_t)(U >> sh);
    } else {
        lo = (uint64_t)((L >> sh) + 1);
        hi = (uint64_t)(((U + unit - 1) >> sh) - 1);
    }
    if (lo > hi || hi >= REPR_P10[19])
        return 0;
    /* j largest with a multiple of 10^j in [lo, hi]: 10^j <= hi - lo + 1 always has one */
    j = repr_ndigits(hi - lo + 1) - 1;
    {
        uint64_t q = repr_div_p10(hi, j);
        while (j < 18 && q / 10 * REPR_P10[j + 1] >= lo && q >= 10) {
            q /= 10;
            j++;
        }
    }
    /* the multiples of 10^j in [lo, hi] are contiguous and X is in the interval: the nearest
     * of them is floor(X / 10^j) or the next one */
    step = REPR_P10[j];
    {
        uint64_t xq = (uint64_t)(M >> s), r, c0, near, other;
        repr_u128 fr = M & (((repr_u128)1 << s) - 1), twice, half;
        int near_ok, other_ok;
        c0 = repr_div_p10(xq, j);
        r = xq - c0 * step;             /* X / 10^j = c0 + (r + fr / 2^s) / 10^j */
        twice = ((repr_u128)r << (s + 1)) + (fr << 1);
        half = (repr_u128)step << s;
        if (twice < half)
            near = c0, other = c0 + 1;
        else if (twice > half)
            near = c0 + 1, other = c0;
        else                            /* halfway: the even one, as dtoa rounds its last digit */
            near = (c0 & 1) ? c0 + 1 : c0, other = (c0 & 1) ? c0 : c0 + 1;
        near_ok = near * step >= lo && near * step <= hi;
        other_ok = other * step >= lo && other * step <= hi;
        if (!near_ok && !other_ok)
            return 0;
        c = near_ok ? near : other;
    }
    *c_out = c;
    *p_out = j - k;
    return 1;
}
#else
#define REPR_EXACT 0
#endif

/* Exactly k decimal digits of x (leading zeros too), written backwards to end at `end`. */
static inline void repr_digits(char *end, uint64_t x, int k)
{
    static const char pairs[] = "00010203040506070809101112131415161718192021222324"
                                "25262728293031323334353637383940414243444546474849"
                                "50515253545556575859606162636465666768697071727374"
                                "75767778798081828384858687888990919293949596979899";
    while (k >= 2) {
        uint64_t d = x % 100;
        x /= 100;
        end -= 2;
        memcpy(end, pairs + 2 * d, 2);
        k -= 2;
    }
    if (k)
        *--end = (char)('0' + x % 10);
}

/* The text of (-1)^negative c 10^p (c > 0) as repr lays it out, at o; returns its end (no
 * NUL written). */
static inline char *repr_layout(char *o, int negative, uint64_t c, int p)
{
    int n, decpt, i;
    while (c % 10 == 0) {           /* c 10^p with no trailing zero */
        c /= 10;
        p++;
    }
    n = repr_ndigits(c);
    decpt = n + p;                  /* x = 0.d1 d2 ... x 10^decpt */
    if (negative)
        *o++ = '-';
    if (decpt <= -4 || decpt > 16) {        /* 1e-05, 1.5e+16 */
        int ex = decpt - 1, ax = ex < 0 ? -ex : ex;
        repr_digits(o + 1 + n, c, n);       /* then the first digit moves before the point */
        o[0] = o[1];
        if (n > 1) {
            o[1] = '.';
            o += n + 1;
        } else {
            o += 1;
        }
        *o++ = 'e';
        *o++ = ex < 0 ? '-' : '+';
        if (ax >= 100)
            *o++ = (char)('0' + ax / 100);
        *o++ = (char)('0' + ax / 10 % 10);
        *o++ = (char)('0' + ax % 10);
    } else if (decpt <= 0) {                 /* 0.00123 */
        *o++ = '0';
        *o++ = '.';
        for (i = 0; i < -decpt; i++)
            *o++ = '0';
        repr_digits(o + n, c, n);
        o += n;
    } else if (decpt >= n) {                 /* 1200.0 */
        repr_digits(o + n, c, n);
        o += n;
        for (i = n; i < decpt; i++)
            *o++ = '0';
        *o++ = '.';
        *o++ = '0';
    } else {                                 /* 12.5 */
        int k = n - decpt;
        uint64_t high = c / REPR_P10[k];    /* one division: a loop of k would be a chain */
        repr_digits(o + decpt, high, decpt);
        o[decpt] = '.';
        repr_digits(o + n + 1, c - high * REPR_P10[k], k);
        o += n + 1;
    }
    return o;
}

/* The repr of x at o (REPR_SIZE chars of room) and its end (no NUL), or NULL when x needs
 * the fallback (a finite non-zero x outside the exact path). */
static inline char *repr_fast(double x, char *o)
{
    if (x != x) {
        memcpy(o, "nan", 3);
        return o + 3;
    }
    if (x == 0.0) {
        if (signbit(x))
            *o++ = '-';
        memcpy(o, "0.0", 3);
        return o + 3;
    }
    if (x - x != 0.0) {
        if (x < 0)
            *o++ = '-';
        memcpy(o, "inf", 3);
        return o + 3;
    }
#if REPR_EXACT
    {
        uint64_t c;
        int p;
        if (repr_shortest(fabs(x), &c, &p))
            return repr_layout(o, x < 0, c, p);
    }
#endif
    return NULL;
}

/* The fallback without Python, for x finite and non-zero: the shortest "%.*e" that strtod
 * reads back as x (17 significant digits always do), laid out as repr; returns the end (no
 * NUL). */
static inline char *repr_printf(double x, char *o)
{
    char e[REPR_SIZE];
    double ax = fabs(x);
    int prec;
    for (prec = 0;; prec++) {
        const char *q = e;
        uint64_t c = 0;
        int nd = 0, p, d;
        snprintf(e, sizeof e, "%.*e", prec, ax);
        for (; *q != 'e'; q++)
            if (*q != '.') {
                c = c * 10 + (uint64_t)(*q - '0');
                nd++;
            }
        p = atoi(q + 1) - nd + 1;           /* ax ~ c 10^p, c the nearest of prec + 1 digits */
        if (prec == 16 || strtod(e, NULL) == ax)     /* 17 digits always read back */
            return repr_layout(o, x < 0, c, p);
        /* Just below a power of two the interval that reads back as x is narrower on that
         * side: the nearest decimal can miss it while its neighbour on the wide side is in. */
        for (d = -1; d <= 1; d += 2) {
            snprintf(e, sizeof e, "%llue%d", (unsigned long long)(c + (uint64_t)d), p);
            if (strtod(e, NULL) == ax)
                return repr_layout(o, x < 0, c + (uint64_t)d, p);
        }
    }
}

/* Python's repr() of x in buf (REPR_SIZE chars), NUL-terminated; returns buf. */
static inline const char *repr_real(double x, char *buf)
{
    char *end = repr_fast(x, buf);
    if (end == NULL)
        end = repr_printf(x, buf);
    *end = '\0';
    return buf;
}

#endif
