/* What every C module of the native FMUs shares (C99, no library): the visibility of
 * internal functions and the test for a finite double.  It includes nothing, so that
 * every module can include it without a circle (tests/test_c_includes.py). */
#ifndef NATIVE_H
#define NATIVE_H

/* Internal functions are hidden: only the fmi2 functions are exported. */
#if defined(__GNUC__) && !defined(_WIN32)
#define NATIVE_INTERNAL __attribute__((visibility("hidden")))
#else
#define NATIVE_INTERNAL
#endif

/* printf-style arguments checked by the compiler.  On mingw plain `printf` means the Microsoft
 * format (no %zu); the binaries are built with mingw's own C99 printf
 * (__USE_MINGW_ANSI_STDIO), whose format is gnu_printf. */
#if defined(__MINGW32__)
#define NATIVE_PRINTF(fmt, args) __attribute__((format(gnu_printf, fmt, args)))
#elif defined(__GNUC__)
#define NATIVE_PRINTF(fmt, args) __attribute__((format(printf, fmt, args)))
#else
#define NATIVE_PRINTF(fmt, args)
#endif

/* 1 when x is finite (isfinite without relying on C99 classification macros' availability). */
static inline int finite_value(double x)
{
    return x == x && x - x == 0.0;
}

#endif
