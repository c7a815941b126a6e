/* The compiled stepping loop of the runner: one chunk of communication steps, Jacobi or
 * Gauss-Seidel, straight through the FMUs' fmi2DoStep / fmi2Get* / fmi2Set* pointers.
 *
 * It is the body of formation_fmu.cosim.algorithms.JacobiStepper.run_chunk (and of
 * GaussSeidelStepper.run_chunk) statement for statement, on the same buffers: the Python side
 * (formation_fmu/cosim/compiled.py) fills one fl_run with the raw addresses of the runner's
 * preallocated value-reference arrays, exchange buffers, connection map and result rows, and
 * calls fl_jacobi / fl_gauss_seidel through ctypes.  A chunk returns at its end or at the first
 * status worse than fmi2Warning, saying which call failed at which time; the Python side then
 * raises the same FMUError the Python loop raises.  Times are t_k = t0 + k h, the last point
 * exactly the stop time, as in the Python loop (built with -ffp-contract=off: no fused
 * multiply-add, so every time is the same double).
 *
 * The module's Python content is the two function addresses (and the layout version), so that
 * `import formation_fmu.cosim._steploop` says whether the compiled loop was built, the
 * addresses of the two FMI 3.0 adapters (fmi3_xfer, fmi3_dostep: a module built before them
 * has none, and FMI 3.0 runs then step in the Python loop), and format_csv, the CSV writer's
 * formatter (formation_fmu/cosim/sinks.py); and log_proxy, set_log_target: the FMI 2.0 logger
 * the runner's own loader gives its FMUs (formation_fmu/cosim/loader.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "shortest_repr.h"

#define FL_LAYOUT 1
#define FL_WARNING 1

typedef int (*fl_dostep_fn)(void *c, double t, double h, int no_prior);
typedef int (*fl_xfer_fn)(void *c, const unsigned int *vr, size_t n, void *values);

/* An FMI 3.0 instance's call made in the FMI 2.0 shape the loop calls (formation_fmu.cosim.fmi3):
 * the call's fn is fl_fmi3_xfer or fl_fmi3_dostep, its c an fl_fmi3 (the fmi3 function, the
 * instance).  fmi3Get/SetFloat64 and Int32 take nValues (= nvr: scalars) after the values,
 * fmi3DoStep four out-flags (fmi3Boolean is C's bool); the statuses are numbered alike. */
typedef struct {
    void *fn;
    void *instance;
} fl_fmi3;
typedef int (*fl_fmi3_xfer_fn)(void *c, const unsigned int *vr, size_t nvr, void *values,
                               size_t n_values);
typedef int (*fl_fmi3_dostep_fn)(void *c, double t, double h, bool no_prior, bool *event,
                                 bool *terminate, bool *early_return, double *last_time);

static int fl_fmi3_xfer(void *c, const unsigned int *vr, size_t n, void *values)
{
    const fl_fmi3 *f = (const fl_fmi3 *)c;
    return ((fl_fmi3_xfer_fn)f->fn)(f->instance, vr, n, values, n);
}

static int fl_fmi3_dostep(void *c, double t, double h, int no_prior)
{
    const fl_fmi3 *f = (const fl_fmi3 *)c;
    bool event = false, terminate = false, early_return = false;
    double last_time = t;
    return ((fl_fmi3_dostep_fn)f->fn)(f->instance, t, h, no_prior != 0, &event, &terminate,
                                      &early_return, &last_time);
}

/* One FMI call: fn(c, vr, n, buf), or fn(c, t, h, 1) for doStep (vr, n, buf unused). */
typedef struct {
    void *fn;
    void *c;
    const unsigned int *vr;
    size_t n;
    void *buf;
} fl_call;

/* dst[i] = src[idx[i]] for i < n, elements of `size` bytes (numpy.take). */
typedef struct {
    const char *src;
    const intptr_t *idx;
    char *dst;
    size_t n;
    size_t size;
} fl_prop;

/* One recorded column: a double (is_real) or a 32-bit int of an output buffer. */
typedef struct {
    const char *buf;
    intptr_t idx;
    int64_t is_real;
} fl_col;

/* A range [a, b) of calls or propagations: per instance for Gauss-Seidel. */
typedef struct {
    int64_t a, b;
} fl_range;

typedef struct {
    double t0, h, stop;
    int64_t every, last, passes, simple;
    /* one doStep per instance: SSD order (Jacobi) or stepping order (Gauss-Seidel) */
    int64_t n_inst;
    const fl_call *dosteps;
    const fl_call *gets;
    int64_t n_gets;
    const fl_call *sets;
    int64_t n_sets;
    const fl_prop *props;
    int64_t n_props;
    /* Gauss-Seidel: per instance (in stepping order) its props, sets, gets */
    const fl_range *gs_props, *gs_sets, *gs_gets;
    /* the result rows: row-major, `width` doubles each, `rows_cap` rows */
    double *data;
    int64_t width, rows_cap;
    const fl_col *cols;
    int64_t n_cols;
    /* state, in and out */
    int64_t row, steps_done;
    double t;
    /* the failure, out: status, 0 doStep / 1 get / 2 set / 3 row overflow, index of the call */
    int64_t status, call_kind, call_index;
} fl_run;

static void fl_take(const fl_prop *p)
{
    size_t i;
    if (p->size == sizeof(double)) {
        const double *s = (const double *)p->src;
        double *d = (double *)p->dst;
        for (i = 0; i < p->n; i++)
            d[i] = s[p->idx[i]];
    } else {
        const int32_t *s = (const int32_t *)p->src;
        int32_t *d = (int32_t *)p->dst;
        for (i = 0; i < p->n; i++)
            d[i] = s[p->idx[i]];
    }
}

static int fl_record(fl_run *r, double t)
{
    int64_t i;
    double *row;
    if (r->row >= r->rows_cap) {
        r->status = 3;      /* an error status: the caller raises */
        r->call_kind = 3;
        r->call_index = 0;
        return 0;
    }
    row = r->data + r->row * r->width;
    row[0] = t;
    for (i = 0; i < r->n_cols; i++) {
        const fl_col *c = &r->cols[i];
        row[1 + i] = c->is_real ? ((const double *)c->buf)[c->idx]
                                : (double)((const int32_t *)c->buf)[c->idx];
    }
    r->row++;
    return 1;
}

static int fl_xfer(fl_run *r, const fl_call *calls, int64_t a, int64_t b, int64_t kind)
{
    int64_t i;
    for (i = a; i < b; i++) {
        const fl_call *x = &calls[i];
        int st = ((fl_xfer_fn)x->fn)(x->c, x->vr, x->n, x->buf);
        if (st > FL_WARNING) {
            r->status = st;
            r->call_kind = kind;
            r->call_index = i;
            return 0;
        }
    }
    return 1;
}

static int fl_due(const fl_run *r, int64_t k)
{
    return (k + 1) % r->every == 0 || k + 1 == r->last;
}

/* Jacobi steps k0 .. k1 - 1; returns 0, or the status of the failing call. */
int fl_jacobi(fl_run *r, int64_t k0, int64_t k1)
{
    int64_t k, i, p;
    r->status = 0;
    for (k = k0; k < k1; k++) {
        double t = r->t0 + (double)k * r->h;
        double t_next;
        r->t = t;
        for (i = 0; i < r->n_inst; i++) {
            const fl_call *x = &r->dosteps[i];
            int st = ((fl_dostep_fn)x->fn)(x->c, t, r->h, 1);
            if (st > FL_WARNING) {
                r->status = st;
                r->call_kind = 0;
                r->call_index = i;
                return st;
            }
        }
        r->steps_done = k + 1;
        r->t = t_next = k + 1 < r->last ? r->t0 + (double)(k + 1) * r->h : r->stop;
        for (p = 0; p < r->passes; p++) {
            if (!fl_xfer(r, r->gets, 0, r->n_gets, 1))
                return (int)r->status;
            for (i = 0; i < r->n_props; i++)
                fl_take(&r->props[i]);
            /* one pass: the row is taken before the inputs are set, as in the Python loop */
            if (r->simple && fl_due(r, k) && !fl_record(r, t_next))
                return (int)r->status;
            if (!fl_xfer(r, r->sets, 0, r->n_sets, 2))
                return (int)r->status;
        }
        if (!r->simple && fl_due(r, k) && !fl_record(r, t_next))
            return (int)r->status;
    }
    return 0;
}

/* Gauss-Seidel steps k0 .. k1 - 1; returns 0, or the status of the failing call. */
int fl_gauss_seidel(fl_run *r, int64_t k0, int64_t k1)
{
    int64_t k, i, j;
    r->status = 0;
    for (k = k0; k < k1; k++) {
        double t = r->t0 + (double)k * r->h;
        double t_next = k + 1 < r->last ? r->t0 + (double)(k + 1) * r->h : r->stop;
        for (i = 0; i < r->n_inst; i++) {
            const fl_call *x = &r->dosteps[i];
            int st;
            r->t = t;
            for (j = r->gs_props[i].a; j < r->gs_props[i].b; j++)
                fl_take(&r->props[j]);
            if (!fl_xfer(r, r->sets, r->gs_sets[i].a, r->gs_sets[i].b, 2))
                return (int)r->status;
            st = ((fl_dostep_fn)x->fn)(x->c, t, r->h, 1);
            if (st > FL_WARNING) {
                r->status = st;
                r->call_kind = 0;
                r->call_index = i;
                return st;
            }
            r->t = t_next;
            if (!fl_xfer(r, r->gets, r->gs_gets[i].a, r->gs_gets[i].b, 1))
                return (int)r->status;
        }
        r->steps_done = k + 1;
        if (fl_due(r, k) && !fl_record(r, t_next))
            return (int)r->status;
    }
    return 0;
}

/* ---- CSV rows: every double exactly as Python's repr writes it --------------------------
 *
 * format_csv(buffer, width) -> bytes: the doubles of `buffer` (C order, a multiple of `width`
 * of them), `width` to a line, ',' between, '\n' after each line, each number as float.__repr__
 * writes it: repr_fast of fmu_sources/native_fmi/shortest_repr.h (the formatter the native
 * FMUs' messages use too), and PyOS_double_to_string, the reference, for the doubles outside
 * its exact path.  format_csv releases the GIL while it formats (the exact path allocates
 * nothing: it writes into the bytes object, made beforehand) and takes it back for each
 * fallback only. */

/* The repr of x at o (REPR_SIZE chars of room) and its end (no NUL), or NULL on failure
 * (exception set).  *released: the GIL was released by the caller (its thread state): taken
 * again for the fallback only. */
static char *fl_put_double(char *o, double x, PyThreadState **released)
{
    char *end = repr_fast(x, o), *s;
    size_t len;
    if (end != NULL)
        return end;
    if (released != NULL && *released != NULL)
        PyEval_RestoreThread(*released);
    s = PyOS_double_to_string(x, 'r', 0, Py_DTSF_ADD_DOT_0, NULL);
    if (s != NULL) {
        len = strlen(s);            /* at most 24 (REPR_SIZE's "-2.2250738585072014e-308") */
        if (len < REPR_SIZE) {
            memcpy(o, s, len);
            end = o + len;
        } else {
            PyErr_Format(PyExc_SystemError, "repr of a double in %zu characters", len);
        }
        PyMem_Free(s);
    }
    if (released != NULL && *released != NULL)
        *released = end != NULL ? PyEval_SaveThread() : NULL;
    return end;
}

static PyObject *fl_format_csv(PyObject *self, PyObject *args)
{
    Py_buffer view;
    Py_ssize_t width, count, i, column;
    PyObject *out = NULL;
    PyThreadState *ts;
    char *o, *start;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*n", &view, &width))
        return NULL;
    if (width < 1 || view.len % (Py_ssize_t)(width * sizeof(double)) != 0) {
        PyErr_Format(PyExc_ValueError, "format_csv: %zd bytes are no whole rows of %zd doubles",
                     view.len, width);
        goto done;
    }
    count = view.len / (Py_ssize_t)sizeof(double);
    /* written straight into the bytes object, REPR_SIZE chars and a separator for each value
     * (no check of room per value), cut to size at the end */
    out = PyBytes_FromStringAndSize(NULL, (count + 1) * (REPR_SIZE + 1));
    if (out == NULL)
        goto done;
    start = o = PyBytes_AS_STRING(out);
    /* without the GIL (another thread steps meanwhile); taken back for a fallback */
    ts = PyEval_SaveThread();
    column = width;
    for (i = 0; i < count; i++) {
        double x;
        memcpy(&x, (const char *)view.buf + i * sizeof(double), sizeof(double));
        o = fl_put_double(o, x, &ts);
        if (o == NULL) {
            if (ts != NULL)
                PyEval_RestoreThread(ts);
            Py_CLEAR(out);
            goto done;
        }
        if (--column) {         /* a count, not (i + 1) % width: a division per value */
            *o++ = ',';
        } else {
            *o++ = '\n';
            column = width;
        }
    }
    PyEval_RestoreThread(ts);
    _PyBytes_Resize(&out, (Py_ssize_t)(o - start));
done:
    PyBuffer_Release(&view);
    return out;
}

/* repr_double(x) -> str, through format_csv's path (for the tests). */
static PyObject *fl_repr_double(PyObject *self, PyObject *arg)
{
    char buf[REPR_SIZE], *end;
    double x = PyFloat_AsDouble(arg);
    (void)self;
    if (x == -1.0 && PyErr_Occurred())
        return NULL;
    end = fl_put_double(buf, x, NULL);
    return end != NULL ? PyUnicode_FromStringAndSize(buf, (Py_ssize_t)(end - buf)) : NULL;
}

/* shortest(x) -> (c, p) or None: the exact path's digits, None where it falls back (tests). */
static PyObject *fl_py_shortest(PyObject *self, PyObject *arg)
{
    uint64_t c;
    int p;
    double x = PyFloat_AsDouble(arg);
    (void)self;
    if (x == -1.0 && PyErr_Occurred())
        return NULL;
#if REPR_EXACT
    if (repr_shortest(fabs(x), &c, &p))
        return Py_BuildValue("(Ki)", (unsigned long long)c, p);
#else
    (void)c, (void)p;
#endif
    Py_RETURN_NONE;
}

/* The FMI 2.0 logger callback is variadic (the message is a printf format), which ctypes cannot
 * receive: fl_log_proxy formats the message and hands the text to the non-variadic callback set
 * by fl_set_log_target (a ctypes function of formation_fmu/cosim/loader.py), as fmpy's
 * logging.c does for fmpy (the same 2048-byte buffer), but with a target of its own, so that
 * fmpy's proxy, which keeps one target per process, is not shared. */
#define FL_MAX_MESSAGE_LENGTH 2048
typedef void (*fl_logger_fn)(void *env, const char *instance, int status, const char *category,
                             const char *message);
static fl_logger_fn fl_log_target = NULL;

static void fl_log_proxy(void *env, const char *instance, int status, const char *category,
                         const char *message, ...)
{
    char buffer[FL_MAX_MESSAGE_LENGTH];
    va_list args;
    if (fl_log_target == NULL)
        return;
    va_start(args, message);
    vsnprintf(buffer, FL_MAX_MESSAGE_LENGTH, message ? message : "", args);
    va_end(args);
    fl_log_target(env, instance, status, category, buffer);
}

static void fl_set_log_target(fl_logger_fn target)
{
    fl_log_target = target;
}

static PyMethodDef fl_methods[] = {
    {"format_csv", fl_format_csv, METH_VARARGS,
     "format_csv(buffer, width) -> bytes: CSV lines of `width` doubles, each as repr writes it."},
    {"repr_double", fl_repr_double, METH_O, "repr_double(x) -> str: x as format_csv writes it."},
    {"shortest", fl_py_shortest, METH_O,
     "shortest(x) -> (c, p) with |x| ~ c 10^p from the exact 128-bit path, or None (fallback)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef fl_module = {
    PyModuleDef_HEAD_INIT, "_steploop",
    "The compiled stepping loop: addresses of fl_jacobi and fl_gauss_seidel (see compiled.py); "
    "format_csv, the CSV rows (see sinks.py).",
    -1, fl_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__steploop(void)
{
    PyObject *m = PyModule_Create(&fl_module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObject(m, "jacobi", PyLong_FromVoidPtr((void *)&fl_jacobi)) < 0 ||
        PyModule_AddObject(m, "gauss_seidel", PyLong_FromVoidPtr((void *)&fl_gauss_seidel)) < 0 ||
        PyModule_AddObject(m, "fmi3_xfer", PyLong_FromVoidPtr((void *)&fl_fmi3_xfer)) < 0 ||
        PyModule_AddObject(m, "fmi3_dostep", PyLong_FromVoidPtr((void *)&fl_fmi3_dostep)) < 0 ||
        PyModule_AddObject(m, "log_proxy", PyLong_FromVoidPtr((void *)&fl_log_proxy)) < 0 ||
        PyModule_AddObject(m, "set_log_target", PyLong_FromVoidPtr((void *)&fl_set_log_target)) < 0 ||
        PyModule_AddIntConstant(m, "LAYOUT", FL_LAYOUT) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
