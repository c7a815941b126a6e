/* The formation errors of a whole run in C: formation_fmu.analysis.metrics.formation_errors,
 * row by row, bit for bit.
 *
 * The specification is the core's scalar formulas, formation_fmu.core.formation's
 * formation_measures and wrap_angle with Python's math (what metrics.formation_errors computes
 * through metrics.ELEMENTWISE).  This module runs the C port of those very functions, the
 * native FormationController's fmu_sources/FormationController/c/formation.c (included below:
 * one copy of the equations), with two of its math calls replaced by those of CPython's math
 * module, which C's differ from:
 *
 *   hypot -> py_hypot: math.hypot of two numbers, CPython 3.10 and 3.11's vector_norm (lossless
 *            scaling, Veltkamp-Dekker squares, compensated sum, one correction of the square
 *            root); C's hypot differs from it in the last bit on about 2.5 % of a paper run's
 *            rows.  metrics.py uses this module only on those Python versions;
 *   atan2 -> py_atan2: math.atan2, CPython's m_atan2 (its special cases, then C's atan2).
 *
 * sin and cos are C's, which math.sin and math.cos call (built with -fno-builtin-sin
 * -fno-builtin-cos: no sincos merged in; -ffp-contract=off: no fused multiply-add).  Rows whose
 * values could make math raise or numpy warn are not taken: errors() returns False for any input
 * that is not finite or above 1e300 in size (no intermediate can overflow below it) and for any
 * result that is not finite, and the caller computes that run as before (tests/test_metrics.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* math.hypot(x, y): CPython 3.10/3.11 Modules/mathmodule.c, math_hypot with two arguments and
 * vector_norm(2, ...), operation for operation. */
static double py_hypot(double x, double y)
{
    const double T27 = 134217729.0;     /* 2**27 + 1 */
    double vec[2], max, scale, oldcsum, csum = 1.0, frac1 = 0.0, frac2 = 0.0, frac3 = 0.0;
    double t, hi, lo, h, v;
    int max_e, i, found_nan;

    vec[0] = fabs(x);
    vec[1] = fabs(y);
    found_nan = isnan(vec[0]) || isnan(vec[1]);
    max = 0.0;
    for (i = 0; i < 2; i++)
        if (vec[i] > max)
            max = vec[i];
    if (isinf(max))
        return max;
    if (found_nan)
        return Py_NAN;
    if (max == 0.0)
        return max;
    frexp(max, &max_e);
    if (max_e >= -1023) {
        scale = ldexp(1.0, -max_e);
        for (i = 0; i < 2; i++) {
            v = vec[i] * scale;
            t = v * T27;
            hi = t - (t - v);
            lo = v - hi;
            v = hi * hi;
            oldcsum = csum;
            csum += v;
            frac1 += (oldcsum - csum) + v;
            v = 2.0 * hi * lo;
            oldcsum = csum;
            csum += v;
            frac2 += (oldcsum - csum) + v;
            frac3 += lo * lo;
        }
        h = sqrt(csum - 1.0 + (frac1 + frac2 + frac3));
        v = h;
        t = v * T27;
        hi = t - (t - v);
        lo = v - hi;
        v = -hi * hi;
        oldcsum = csum;
        csum += v;
        frac1 += (oldcsum - csum) + v;
        v = -2.0 * hi * lo;
        oldcsum = csum;
        csum += v;
        frac2 += (oldcsum - csum) + v;
        v = -lo * lo;
        oldcsum = csum;
        csum += v;
        frac3 += (oldcsum - csum) + v;
        v = csum - 1.0 + (frac1 + frac2 + frac3);
        return (h + v / (2.0 * h)) / scale;
    }
    /* max_e < -1023: divided by max instead of scaled */
    for (i = 0; i < 2; i++) {
        v = vec[i] / max;
        v = v * v;
        oldcsum = csum;
        csum += v;
        frac1 += (oldcsum - csum) + v;
    }
    return max * sqrt(csum - 1.0 + frac1);
}

/* math.atan2(y, x): CPython's m_atan2. */
static double py_atan2(double y, double x)
{
    if (isnan(x) || isnan(y))
        return Py_NAN;
    if (isinf(y)) {
        if (isinf(x)) {
            if (copysign(1., x) == 1.)
                return copysign(0.25 * Py_MATH_PI, y);
            return copysign(0.75 * Py_MATH_PI, y);
        }
        return copysign(0.5 * Py_MATH_PI, y);
    }
    if (isinf(x) || y == 0.) {
        if (copysign(1., x) == 1.)
            return copysign(0., y);
        return copysign(Py_MATH_PI, y);
    }
    return atan2(y, x);
}

/* The C port of core/formation.py and its one dependency (control -> computed_torque), with
 * math's hypot and atan2. */
#define hypot py_hypot
#define atan2 py_atan2
#include "formation.c"
#include "plant.c"
#undef hypot
#undef atan2

/* Largest size of a value taken (see the top). */
#define MAX_SIZE 1e300

static int usable(double x)
{
    return isfinite(x) && fabs(x) <= MAX_SIZE;
}

/* *obj* as a float (*values* NULL) or a C-contiguous float64 buffer held in *view* (returns 1);
 * -1 on error.  *writable*: a buffer to write into. */
static int get_column(PyObject *obj, Py_buffer *view, double *scalar, const double **values,
                      int writable)
{
    if (!writable && (PyFloat_Check(obj) || PyLong_Check(obj))) {
        *scalar = PyFloat_AsDouble(obj);
        *values = NULL;
        return (*scalar == -1.0 && PyErr_Occurred()) ? -1 : 0;
    }
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT |
                           (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (view->itemsize != sizeof(double) || view->format == NULL || strcmp(view->format, "d")) {
        PyErr_SetString(PyExc_TypeError, "errors: float64 arrays expected");
        PyBuffer_Release(view);
        return -1;
    }
    *values = (const double *)view->buf;
    return 1;
}

/* errors(lx, ly, lth, fx, fy, rho_d, phi_d, e_rho, e_phi) -> bool */
static PyObject *fe_errors(PyObject *self, PyObject *args)
{
    PyObject *obj[9], *result = NULL;
    Py_buffer view[9];
    const double *col[9];
    double scalar[9], *e_rho, *e_phi, out[2], a[7];
    Py_ssize_t n = -1, k;
    int i, j, held[9] = {0}, ok = 1;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &obj[0], &obj[1], &obj[2], &obj[3], &obj[4],
                          &obj[5], &obj[6], &obj[7], &obj[8]))
        return NULL;
    for (i = 0; i < 9; i++) {
        int got = get_column(obj[i], &view[i], &scalar[i], &col[i], i >= 7);
        if (got < 0)
            goto done;
        held[i] = got;
        if (!got && i < 5) {
            PyErr_SetString(PyExc_TypeError, "errors: the poses are arrays");
            goto done;
        }
        if (got && n < 0)
            n = view[i].len / (Py_ssize_t)sizeof(double);
        if (got && view[i].len != n * (Py_ssize_t)sizeof(double)) {
            PyErr_SetString(PyExc_ValueError, "errors: arrays of one length expected");
            goto done;
        }
    }
    e_rho = (double *)view[7].buf;
    e_phi = (double *)view[8].buf;
    Py_BEGIN_ALLOW_THREADS
    for (k = 0; k < n && ok; k++) {
        for (j = 0; j < 7; j++) {
            a[j] = col[j] == NULL ? scalar[j] : col[j][k];
            ok = ok && usable(a[j]);
        }
        if (!ok)
            break;
        /* metrics.formation_errors: rho_d - rho, wrap_angle(phi_d - phi) */
        formation_measures(a[0], a[1], a[2], a[3], a[4], out);
        e_rho[k] = a[5] - out[0];
        e_phi[k] = wrap_angle(a[6] - out[1]);
        ok = isfinite(e_rho[k]) && isfinite(e_phi[k]);
    }
    Py_END_ALLOW_THREADS
    result = PyBool_FromLong(ok);
done:
    for (i = 0; i < 9; i++)
        if (held[i])
            PyBuffer_Release(&view[i]);
    return result;
}

/* hypot(x, y), atan2(y, x): the two functions as the kernel computes them (tests). */
static PyObject *fe_hypot(PyObject *self, PyObject *args)
{
    double x, y;
    (void)self;
    if (!PyArg_ParseTuple(args, "dd", &x, &y))
        return NULL;
    return PyFloat_FromDouble(py_hypot(x, y));
}

static PyObject *fe_atan2(PyObject *self, PyObject *args)
{
    double y, x;
    (void)self;
    if (!PyArg_ParseTuple(args, "dd", &y, &x))
        return NULL;
    return PyFloat_FromDouble(py_atan2(y, x));
}

static PyMethodDef fe_methods[] = {
    {"errors", fe_errors, METH_VARARGS,
     "errors(lx, ly, lth, fx, fy, rho_d, phi_d, e_rho, e_phi) -> bool: e_rho, e_phi filled "
     "(True), or a value not taken (False; see the module's source)."},
    {"hypot", fe_hypot, METH_VARARGS, "hypot(x, y): math.hypot as errors() computes it."},
    {"atan2", fe_atan2, METH_VARARGS, "atan2(y, x): math.atan2 as errors() computes it."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef fe_module = {
    PyModuleDef_HEAD_INIT, "_errors",
    "The formation errors of a run in C (formation_fmu.analysis.metrics.formation_errors).",
    -1, fe_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__errors(void)
{
    return PyModule_Create(&fe_module);
}
