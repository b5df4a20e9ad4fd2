/* mbmf._native: the squared-exponential kernel's exp in compiled, vectorised loops.
 *
 * numpy evaluates the float64 exp with SIMD instructions only on CPUs with AVX-512; on the
 * others (most laptops; AVX2) it calls the C library once per element, about 8 ns each, and
 * the exp becomes a third of J_L (docs/performance.md). The loops here evaluate
 *
 *     exp(x) = 2^n * (1 + 2 P(r) / (Q(r) - P(r))),   r = x - n log 2,   n = round(x / log 2),
 *
 * the rational approximation of Cephes' exp (S. L. Moshier), with integer and IEEE
 * operations alone: no library call, no fused multiply-add (built with -ffp-contract=off),
 * so the compiler vectorises them and every code path (SSE2, AVX2) gives the same bits on
 * every x86-64 CPU. Accuracy: within 1 ulp of the exact value for -708 <= x <= log(DBL_MAX)
 * (tests/test_native.py, against numpy's exp and extended precision); exp(x) = 0 for
 * x < -708 (the exact value is below 3.3e-308, a subnormal number or just above the smallest
 * normal one), +inf above log(DBL_MAX), NaN for NaN.
 *
 * Functions (each on C-contiguous float64 arrays, in place where it says so):
 *   exp_inplace(a, floor=-inf, tiny=0.0): a = exp(max(a, floor)); values below tiny set to 0
 *       (the predictor's floor and flush of far rows, mbmf.models.gp, fused in one pass).
 *   se_kernel(A, BT, out): out[i, j] = exp(-0.5 * sum_d (A[i, d] - BT[d, j])^2), A (M, D),
 *       BT (D, N), out (M, N): the SE kernel's correlation on inputs already divided by the
 *       lengthscales, from the differences themselves (not |a|^2 + |b|^2 - 2 a.b).
 *   path(): "avx2" or "generic", the code path this CPU runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdint.h>
#include <string.h>

#define EXP_LO (-708.0)
#define EXP_HI 709.782712893383973096 /* log(DBL_MAX) */

static const double LOG2E = 1.4426950408889634074;
static const double C1 = 6.93145751953125E-1; /* log 2 = C1 + C2, C1 with few bits */
static const double C2 = 1.42860682030941723212E-6;
static const double SHIFT = 6755399441055744.0; /* 1.5 * 2^52: x + SHIFT - SHIFT rounds */
static const double P0 = 1.26177193074810590878E-4;
static const double P1 = 3.02994407707441961300E-2;
static const double P2 = 9.99999999999999999910E-1;
static const double Q0 = 3.00198505138664455042E-6;
static const double Q1 = 2.52448340349684104192E-3;
static const double Q2 = 2.27265548208155028766E-1;
static const double Q3 = 2.00000000000000000009E0;

static inline double bits_to_double(int64_t u) {
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

static inline int64_t double_to_bits(double d) {
    int64_t u;
    memcpy(&u, &d, sizeof u);
    return u;
}

/* exp(x), branch-free so that loops over it vectorise. */
static inline double exp1(double x) {
    double xc = x < EXP_LO ? EXP_LO : x; /* NaN compares false and stays NaN */
    xc = xc > EXP_HI ? EXP_HI : xc;
    double t = xc * LOG2E + SHIFT; /* n + SHIFT, n = round(x / log 2) in [-1021, 1024] */
    double nd = t - SHIFT;
    int64_t n = double_to_bits(t) - double_to_bits(SHIFT);
    double r = xc - nd * C1;
    r = r - nd * C2;
    double rr = r * r;
    double px = r * ((P0 * rr + P1) * rr + P2);
    double qx = ((Q0 * rr + Q1) * rr + Q2) * rr + Q3;
    double e = 2.0 * (1.0 + 2.0 * (px / (qx - px))); /* 2 exp(r): scaled by 2^(n - 1) */
    double y = e * bits_to_double((n + 1022) << 52);
    y = x < EXP_LO ? 0.0 : y;
    y = x > EXP_HI ? HUGE_VAL : y;
    return x != x ? x : y;
}

/* The loops, once per code path (the same source, so the same operations). */
#define DEFINE_LOOPS(SUFFIX, ATTR)                                                          \
    ATTR static void exp_loop_##SUFFIX(double *a, Py_ssize_t n, double floor_, double tiny) { \
        for (Py_ssize_t k = 0; k < n; k++) {                                                \
            double x = a[k] < floor_ ? floor_ : a[k];                                       \
            double y = exp1(x);                                                             \
            a[k] = y < tiny ? 0.0 : y;                                                      \
        }                                                                                   \
    }                                                                                       \
    ATTR static void se_loop_##SUFFIX(const double *A, const double *BT, double *out,       \
                                      Py_ssize_t M, Py_ssize_t N, Py_ssize_t D) {           \
        for (Py_ssize_t i = 0; i < M; i++) {                                                \
            double *row = out + i * N;                                                      \
            for (Py_ssize_t j = 0; j < N; j++) row[j] = 0.0;                                \
            for (Py_ssize_t d = 0; d < D; d++) {                                            \
                const double a = A[i * D + d];                                              \
                const double *b = BT + d * N;                                               \
                for (Py_ssize_t j = 0; j < N; j++) {                                        \
                    double t = a - b[j];                                                    \
                    row[j] += t * t;                                                        \
                }                                                                           \
            }                                                                               \
            for (Py_ssize_t j = 0; j < N; j++) row[j] = exp1(-0.5 * row[j]);                \
        }                                                                                   \
    }

DEFINE_LOOPS(generic, )

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define HAVE_AVX2_PATH 1
DEFINE_LOOPS(avx2, __attribute__((target("avx2"))))
#endif

typedef void (*exp_fn)(double *, Py_ssize_t, double, double);
typedef void (*se_fn)(const double *, const double *, double *, Py_ssize_t, Py_ssize_t,
                      Py_ssize_t);
static exp_fn exp_loop = exp_loop_generic;
static se_fn se_loop = se_loop_generic;
static const char *path_name = "generic";

static int select_path(const char *want) {
    if (strcmp(want, "generic") == 0) {
        exp_loop = exp_loop_generic;
        se_loop = se_loop_generic;
        path_name = "generic";
        return 0;
    }
#ifdef HAVE_AVX2_PATH
    if (strcmp(want, "avx2") == 0 && __builtin_cpu_supports("avx2")) {
        exp_loop = exp_loop_avx2;
        se_loop = se_loop_avx2;
        path_name = "avx2";
        return 0;
    }
#endif
    return -1;
}

/* A writable (or read-only) C-contiguous float64 buffer of the given number of dimensions. */
static int get_buffer(PyObject *obj, Py_buffer *view, int writable, int ndim, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a %sC-contiguous float64 array", name,
                     writable ? "writable " : "");
        return -1;
    }
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0 ||
        (ndim >= 0 && view->ndim != ndim)) {
        PyErr_Format(PyExc_TypeError, "%s must be a float64 array%s", name,
                     ndim == 2 ? " of two dimensions" : "");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *native_exp_inplace(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"a", "floor", "tiny", NULL};
    PyObject *obj;
    double floor_ = -HUGE_VAL, tiny = 0.0;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O|dd", kwlist, &obj, &floor_, &tiny))
        return NULL;
    Py_buffer view;
    if (get_buffer(obj, &view, 1, -1, "a") < 0) return NULL;
    Py_ssize_t n = view.len / 8;
    Py_BEGIN_ALLOW_THREADS exp_loop((double *)view.buf, n, floor_, tiny);
    Py_END_ALLOW_THREADS PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyObject *native_se_kernel(PyObject *self, PyObject *args) {
    PyObject *oa, *ob, *oout;
    if (!PyArg_ParseTuple(args, "OOO", &oa, &ob, &oout)) return NULL;
    Py_buffer a, b, out;
    if (get_buffer(oa, &a, 0, 2, "A") < 0) return NULL;
    if (get_buffer(ob, &b, 0, 2, "BT") < 0) {
        PyBuffer_Release(&a);
        return NULL;
    }
    if (get_buffer(oout, &out, 1, 2, "out") < 0) {
        PyBuffer_Release(&a);
        PyBuffer_Release(&b);
        return NULL;
    }
    Py_ssize_t M = a.shape[0], D = a.shape[1], N = b.shape[1];
    PyObject *result = Py_None;
    if (b.shape[0] != D || out.shape[0] != M || out.shape[1] != N) {
        PyErr_Format(PyExc_ValueError,
                     "shapes do not match: A (%zd, %zd), BT (%zd, %zd), out (%zd, %zd); "
                     "want A (M, D), BT (D, N), out (M, N)",
                     M, D, b.shape[0], N, out.shape[0], out.shape[1]);
        result = NULL;
    } else {
        Py_BEGIN_ALLOW_THREADS se_loop((const double *)a.buf, (const double *)b.buf,
                                       (double *)out.buf, M, N, D);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&a);
    PyBuffer_Release(&b);
    PyBuffer_Release(&out);
    if (result == NULL) return NULL;
    Py_RETURN_NONE;
}

static PyObject *native_path(PyObject *self, PyObject *noargs) {
    return PyUnicode_FromString(path_name);
}

static PyObject *native_use_path(PyObject *self, PyObject *arg) {
    const char *want = PyUnicode_AsUTF8(arg);
    if (want == NULL) return NULL;
    if (select_path(want) < 0) {
        PyErr_Format(PyExc_ValueError, "code path %R is not available on this CPU", arg);
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"exp_inplace", (PyCFunction)(void (*)(void))native_exp_inplace,
     METH_VARARGS | METH_KEYWORDS,
     "exp_inplace(a, floor=-inf, tiny=0.0): a = exp(max(a, floor)), values below tiny set "
     "to 0, in place (a: C-contiguous float64)."},
    {"se_kernel", native_se_kernel, METH_VARARGS,
     "se_kernel(A, BT, out): out[i, j] = exp(-0.5 * sum_d (A[i, d] - BT[d, j])**2); A (M, D), "
     "BT (D, N), out (M, N), C-contiguous float64."},
    {"path", native_path, METH_NOARGS, "The code path in use: 'avx2' or 'generic'."},
    {"use_path", native_use_path, METH_O,
     "use_path(name): run the 'avx2' or the 'generic' loops (for tests; the same bits)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "mbmf._native",
                                    "Compiled, vectorised loops of the SE kernel's exp.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__native(void) {
    select_path("avx2"); /* falls back to the generic loops where AVX2 is missing */
    return PyModule_Create(&module);
}
