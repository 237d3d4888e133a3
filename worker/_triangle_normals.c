/* Triangles' unit geometric normals in C (worker/scene_compile.py `triangle_normals`'s fast path).
 *
 * `fill(triangles, tri_normals, out)`: for each of the n triangles of the (n, 3, 3) float32
 * `triangles`, out[i] = its unit normal (x, y, z) and w = tri_normals[i, 0, 3] (the (n, 3, 4)
 * float32 shading normals' flag), into the (n, 4) float32 `out`, without the GIL.
 *
 * The same bits as the numpy code it stands in for: every step is the same IEEE double operation
 * in the same order (the corners widened to double, e1 = p1 - p0, e2 = p2 - p0, each cross term a
 * product minus a product, the squared length summed x, y then z, its square root, 1 / length,
 * each component times it, then rounded to float), and a degenerate triangle (length 0) gets
 * (x * 0, y * 0, 1) as numpy's `np.where` gives it. Built with -ffp-contract=off: a fused
 * multiply-add would round once where numpy rounds twice.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

static void normals(const float *t, const float *flags, float *out, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; i++, t += 9, flags += 12, out += 4) {
        double v0x = t[0], v0y = t[1], v0z = t[2];
        double e1x = (double)t[3] - v0x, e1y = (double)t[4] - v0y, e1z = (double)t[5] - v0z;
        double e2x = (double)t[6] - v0x, e2y = (double)t[7] - v0y, e2z = (double)t[8] - v0z;
        double xa = e1y * e2z, xb = e1z * e2y;
        double ya = e1z * e2x, yb = e1x * e2z;
        double za = e1x * e2y, zb = e1y * e2x;
        double x = xa - xb, y = ya - yb, z = za - zb;
        double xx = x * x, yy = y * y, zz = z * z;
        double length = sqrt((xx + yy) + zz);
        int ok = length > 0;
        double inv = ok ? 1.0 / length : 0.0;
        out[0] = (float)(x * inv);
        out[1] = (float)(y * inv);
        out[2] = ok ? (float)(z * inv) : 1.0f;
        out[3] = flags[3];
    }
}

static int take(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t row_floats, const char *name, Py_ssize_t *rows) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (view->itemsize != 4 || view->format == NULL || strcmp(view->format, "f") != 0 || view->len % (4 * row_floats) != 0) {
        PyErr_Format(PyExc_ValueError, "%s: a C-contiguous float32 array of rows of %zd floats", name, row_floats);
        PyBuffer_Release(view);
        return -1;
    }
    *rows = view->len / (4 * row_floats);
    return 0;
}

static PyObject *fill(PyObject *self, PyObject *args) {
    PyObject *tri_obj, *flag_obj, *out_obj;
    if (!PyArg_ParseTuple(args, "OOO", &tri_obj, &flag_obj, &out_obj)) return NULL;
    Py_buffer tri, flag, out;
    Py_ssize_t n, n_flags, n_out;
    if (take(tri_obj, &tri, 0, 9, "triangles", &n) < 0) return NULL;
    if (take(flag_obj, &flag, 0, 12, "tri_normals", &n_flags) < 0) {
        PyBuffer_Release(&tri);
        return NULL;
    }
    if (take(out_obj, &out, 1, 4, "out", &n_out) < 0) {
        PyBuffer_Release(&tri);
        PyBuffer_Release(&flag);
        return NULL;
    }
    PyObject *result = NULL;
    if (n_flags != n || n_out != n) {
        PyErr_Format(PyExc_ValueError, "%zd triangles, %zd rows of tri_normals, %zd of out", n, n_flags, n_out);
    } else {
        Py_BEGIN_ALLOW_THREADS normals((const float *)tri.buf, (const float *)flag.buf, (float *)out.buf, n);
        Py_END_ALLOW_THREADS result = Py_None;
        Py_INCREF(result);
    }
    PyBuffer_Release(&tri);
    PyBuffer_Release(&flag);
    PyBuffer_Release(&out);
    return result;
}

static PyMethodDef methods[] = {
    {"fill", fill, METH_VARARGS, "fill(triangles, tri_normals, out): the unit geometric normals, w = tri_normals[:, 0, 3]"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_triangle_normals", "Triangles' geometric normals in C (worker/scene_compile.py)", -1, methods};

PyMODINIT_FUNC PyInit__triangle_normals(void) { return PyModule_Create(&module); }
