/* A double as Python's repr writes it: the one formatter of the project's C code, included by
 * the native FMUs (fmi.c and params.c, for their messages) and by the runner's compiled loop
 * (src/formation_fmu/cosim/_steploop.c, for the CSV's numbers).  C99 and libc only; every
 * function is static inline, so each includer compiles its own copy and nothing is exported.
 *
 * float.__repr__ (PyOS_double_to_string(x, 'r', 0, Py_DTSF_ADD_DOT_0, NULL)) writes the
 * shortest digits that read back to the same double, the nearest to it among those, laid out
 * as "1.0", "0.0001", "1e-05", "1e+16", "-2.5", "nan", "-inf", "-0.0".
 *
 * repr_shortest finds those digits exactly with 64- and 128-bit integers for 2^-33 <= |x| <
 * 2^51 (about 1.2e-10 to 2.3e15: nearly every number the models and the runner print), after
 * Schubfach (R. Giulietti, "The Schubfach way to render doubles", 2020; written here from the
 * paper, no code taken): x = m 2^e scaled by 10^K, K = -floor(log10 2^e) (of 3/4 2^e below a
 * power of two), is X = m 5^K / 2^s exactly (5^K < 2^64), and the interval of reals that round
 * to x (half an ulp each side, a quarter below a power of two) has a width in [1, 10) at that
 * scale.  So it holds at most one multiple of ten, the shortest digits if there is one (X's
 * floor rounded down or up to ten); else the shortest are the nearer of floor(X) and
 * floor(X) + 1 that is in it (of two equally near, the even one, as dtoa rounds its last
 * digit).  Both are found without a jump.
 * repr_layout writes the digits (two 8-digit halves, two pairs at a time, no chain of
 * divisions) and copies them into repr's layout in blocks of fixed size.
 *
 * On the values of a paper-native.ssp run (20,001 rows of 50, 80 % with 16-17 digits) the CSV
 * formatter takes 23-29 ns a value where the exact 128-bit search for the largest 10^j with a
 * multiple in the interval, which this replaced, took 56-62 (benchmarks/bench_output.py
 * --formatter, docs/performance.md).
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

#if defined(__SIZEOF_INT128__)
#define REPR_EXACT 1
__extension__ typedef unsigned __int128 repr_u128;

static const uint64_t REPR_P5[28] = {
    1ULL, 5ULL, 25ULL, 125ULL, 625ULL, 3125ULL, 15625ULL, 78125ULL, 390625ULL, 1953125ULL,
    9765625ULL, 48828125ULL, 244140625ULL, 1220703125ULL, 6103515625ULL, 30517578125ULL,
    152587890625ULL, 762939453125ULL, 3814697265625ULL, 19073486328125ULL, 95367431640625ULL,
    476837158203125ULL, 2384185791015625ULL, 11920928955078125ULL, 59604644775390625ULL,
    298023223876953125ULL, 1490116119384765625ULL, 7450580596923828125ULL};

/* The shortest digits of |x| (2^-33 <= |x| < 2^51): *c_out and the power of ten *p_out of its
 * last digit (|x| = c 10^p as repr writes it, c < 10^17).  Returns 0 when the exact path does
 * not apply (the caller falls back). */
static inline int repr_shortest(double x, uint64_t *c_out, int *p_out)
{
    uint64_t bits, m, p5, si, q, r, f, one, hl, hu, tens;
    int be, e, K, s, g, irregular, ten_low, ten_high, low_in, high_in, low_nearer, pick, ten;
    repr_u128 A;
    memcpy(&bits, &x, sizeof bits);
    be = (int)((bits >> 52) & 0x7FF);
    if (be < 1023 - 33 || be > 1023 + 50)
        return 0;                   /* zero, subnormal, inf, nan, and the rest of the range */
    m = (bits & ((1ULL << 52) - 1)) | (1ULL << 52);
    e = be - 1075;                  /* x = m 2^e, e in [-85, -2] */
    irregular = m == (1ULL << 52);  /* a power of two: a quarter of an ulp below */
    /* K = -floor(log10(ulp)), of 3/4 ulp for a power of two (Schubfach's flog10pow2 and
     * flog10threeQuartersPow2): the interval's width scaled by 10^K is in [1, 10) */
    K = -(int)(((int64_t)e * 1262611 - (irregular ? 524031 : 0)) >> 22);
    s = -(e + K);                   /* X = x 10^K = m 5^K / 2^s, K in [1, 26], s in [1, 59] */
    p5 = REPR_P5[K];
    A = (repr_u128)m * p5;
    si = ((uint64_t)(A >> 64) << (64 - s)) | ((uint64_t)A >> s);    /* floor(X): 16-17 digits */
    /* In units of 2^-(s+g) (g = 2 for a power of two, else 1) the ulp scaled is 2^g p5 and
     * the interval is X - hl to X + hu, hl = p5 (half an ulp, a quarter for a power of two),
     * hu = half an ulp; X = si + f / one.  All below 2^64: one <= 2^61, hu < 13.4 2^59. */
    g = 1 + irregular;
    one = 1ULL << (s + g);
    f = ((uint64_t)A & ((1ULL << s) - 1)) << g;
    hl = p5;
    hu = p5 << irregular;
    /* The ends are never integers ((2m +- 1) 5^K / 2^(s+1), (4m - 1) 5^K / 2^(s+2), s >= 1), so
     * that they are in when m is even (round-half-even) changes nothing here. */
    /* At most one multiple of ten is in the interval (width < 10): si - r or si - r + 10.
     * If one is, it is the shortest (its trailing zeros go in repr_layout).  Otherwise the
     * shortest is the integer nearest X of si and si + 1 in the interval (of two equally
     * near, the even one, as dtoa rounds its last digit).  Both are worked out and one
     * chosen without a jump (which one is as good as random).  hl < 5 one and
     * hu + f < 8 one, so r <= 4 and r >= 3 are necessary and keep the products in range. */
    q = si / 10;
    r = si - q * 10;
    ten_low = (r <= 4) & (r * one + f < hl);
    ten_high = (r >= 3) & ((10 - r) * one < hu + f);
    low_in = f < hl;
    high_in = one < hu + f;
    low_nearer = ((f << 1) < one) | (((f << 1) == one) & ((si & 1) == 0));
    pick = low_in & (low_nearer | !high_in);
    ten = ten_low | ten_high;
    tens = 0 - (uint64_t)ten;       /* all ones when a multiple of ten is in */
    *c_out = ((q + (uint64_t)ten_high) & tens) | ((si + (uint64_t)!pick) & ~tens);
    *p_out = ten - K;
    return ten_low | ten_high | low_in | high_in;     /* (neither in: cannot happen) */
}
#else
#define REPR_EXACT 0
#endif

static const char REPR_PAIRS[201] = "00010203040506070809101112131415161718192021222324"
                                    "25262728293031323334353637383940414243444546474849"
                                    "50515253545556575859606162636465666768697071727374"
                                    "75767778798081828384858687888990919293949596979899";

/* The 8 decimal digits of x < 10^8 (leading zeros too) at d: four pairs, each found from x
 * in two divisions by constants (multiplications), not a chain of eight. */
static inline void repr_8digits(char *d, uint32_t x)
{
    uint32_t hi = x / 10000, lo = x % 10000;
    memcpy(d, REPR_PAIRS + 2 * (hi / 100), 2);
    memcpy(d + 2, REPR_PAIRS + 2 * (hi % 100), 2);
    memcpy(d + 4, REPR_PAIRS + 2 * (lo / 100), 2);
    memcpy(d + 6, REPR_PAIRS + 2 * (lo % 100), 2);
}

/* The text of (-1)^negative c 10^p (c > 0, c < 10^17 once its trailing zeros are gone) as
 * repr lays it out, at o (REPR_SIZE chars of room); returns its end (no NUL written).  The 17
 * digits of c (leading zeros too) and zeros after them go to a buffer; the text is copied out
 * of it in blocks of fixed size, some reaching beyond the text's end (within REPR_SIZE). */
static inline char *repr_layout(char *o, int negative, uint64_t c, int p)
{
    char d[48];
    const char *s;
    int n, decpt;
    if (c % 10 == 0) {              /* c 10^p with no trailing zero: at most 19 of them */
        if (c % 10000000000000000ULL == 0)
            c /= 10000000000000000ULL, p += 16;
        if (c % 100000000 == 0)
            c /= 100000000, p += 8;
        if (c % 10000 == 0)
            c /= 10000, p += 4;
        if (c % 100 == 0)
            c /= 100, p += 2;
        if (c % 10 == 0)
            c /= 10, p += 1;
    }
    n = repr_ndigits(c);
    {
        uint64_t top = c / 100000000;
        uint32_t d0 = (uint32_t)top / 100000000;
        d[0] = (char)('0' + d0);
        repr_8digits(d + 1, (uint32_t)top - d0 * 100000000);
        repr_8digits(d + 9, (uint32_t)(c - top * 100000000));
        memcpy(d + 17, "0000000000000000000000000000000", 31);
    }
    s = d + 17 - n;                 /* the n digits, then zeros */
    decpt = n + p;                  /* x = 0.d1 d2 ... x 10^decpt */
    *o = '-';                       /* kept when negative (no jump on the sign) */
    o += negative;
    if (decpt <= -4 || decpt > 16) {        /* 1e-05, 1.5e+16 */
        int ex = decpt - 1, ax = ex < 0 ? -ex : ex;
        o[0] = s[0];
        if (n > 1) {
            o[1] = '.';
            memcpy(o + 2, s + 1, 16);
            o += n + 1;
        } else {
            o += 1;
        }
        o[0] = 'e';
        o[1] = ex < 0 ? '-' : '+';
        if (ax >= 100) {
            o[2] = (char)('0' + ax / 100);
            memcpy(o + 3, REPR_PAIRS + 2 * (ax % 100), 2);
            return o + 5;
        }
        memcpy(o + 2, REPR_PAIRS + 2 * ax, 2);
        return o + 4;
    } else if (decpt <= 0) {                 /* 0.00123 */
        memcpy(o, "0.000", 5);
        memcpy(o + 2 - decpt, s, 24);
        return o + 2 - decpt + n;
    } else if (decpt >= n) {                 /* 1200.0: the zeros after the digits */
        memcpy(o, s, 16);
        o[decpt] = '.';
        o[decpt + 1] = '0';
        return o + decpt + 2;
    } else {                                 /* 12.5 */
        memcpy(o, s, 16);
        o[decpt] = '.';
        if (decpt <= 14)                     /* the n - decpt <= 16 digits after the point */
            memcpy(o + decpt + 1, s + decpt, 16);
        else                                 /* 1 or 2 (and within REPR_SIZE) */
            memcpy(o + decpt + 1, s + decpt, 2);
        return o + n + 1;
    }
}

/* The repr of x at o (REPR_SIZE chars of room) and its end (no NUL), or NULL when x needs
 * the fallback (a finite non-zero x outside the exact path). */
static inline char *repr_fast(double x, char *o)
{
#if REPR_EXACT
    {
        uint64_t c;
        int p;
        if (repr_shortest(fabs(x), &c, &p))    /* first: nearly every number goes this way */
            return repr_layout(o, x < 0, c, p);
    }
#endif
    if (x != x) {
        memcpy(o, "nan", 3);
        return o + 3;
    }
    if (x == 0.0) {
        *o = '-';
        o += signbit(x) != 0;
        memcpy(o, "0.0", 3);
        return o + 3;
    }
    if (x - x != 0.0) {
        if (x < 0)
            *o++ = '-';
        memcpy(o, "inf", 3);
        return o + 3;
    }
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
