/* Wavefront OBJ scanning in C: the numbers of the v / vt / vn / f lines in one pass
 * over the file's bytes, without the GIL (service/scene/meshfile.py's fast path).
 *
 * Two calls: `count(data)` sizes the arrays (lines of each kind, face corners and the
 * file's corner layout k: 1 "v", 2 "v/t", 3 "v/t/n" or "v//n"); `fill(data, v, vt, vn,
 * corners, sizes)` parses into them (numpy arrays the caller allocated from the counts,
 * each checked here against what is written; `base` when data is a later part of the file,
 * cut at a line start: the v / vt / vn lines before it, which relative indices count back
 * over, so that meshfile.py fills the two halves of a large file on two threads at once).
 * It is an accelerator only: it takes the
 * plain layout meshfile.py's numpy reader takes, and on anything else (a number that
 * is not a plain decimal, a short line, mixed corner layouts, an indented line, a line
 * continuation) it answers None and the numpy reader runs, which gives the reason or
 * hands the file to trimesh. So a file this accepts reads exactly as the numpy
 * reader reads it: decimals are converted correctly rounded (exact integer mantissa
 * over a power of ten where that is exact, strtod otherwise), as numpy's parser does.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* whitespace as meshfile._WS: \t \n \v \f \r and space */
static int is_ws(unsigned char c) { return c == ' ' || (c >= 9 && c <= 13); }

enum kind { OTHER, V, VT, VN, F };

/* The kind of the line starting at p (end: one past the buffer). A byte beyond the
 * buffer reads as a newline, as the numpy reader appends one. */
static enum kind line_kind(const unsigned char *p, const unsigned char *end) {
    unsigned char c0 = p < end ? p[0] : '\n';
    unsigned char c1 = p + 1 < end ? p[1] : '\n';
    unsigned char c2 = p + 2 < end ? p[2] : '\n';
    if (c0 == 'v' && is_ws(c1)) return V;
    if (c0 == 'v' && c1 == 't' && is_ws(c2)) return VT;
    if (c0 == 'v' && c1 == 'n' && is_ws(c2)) return VN;
    if (c0 == 'f' && is_ws(c1)) return F;
    return OTHER;
}

static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* One decimal token [p, q): [+-] digits [. digits] [e [+-] digits] (at least one mantissa
 * digit). Returns 0 and *out, or -1 for anything else (the caller falls back). */
static int parse_double(const unsigned char *p, const unsigned char *q, double *out) {
    const unsigned char *s = p;
    int neg = 0;
    if (s < q && (*s == '+' || *s == '-')) neg = *s++ == '-';
    uint64_t m = 0;
    int digits = 0, mantissa_digits = 0, frac = 0;
    while (s < q && *s >= '0' && *s <= '9') {
        if (m || *s != '0') digits++;
        if (digits <= 19) m = m * 10 + (uint64_t)(*s - '0');
        mantissa_digits++;
        s++;
    }
    if (s < q && *s == '.') {
        s++;
        while (s < q && *s >= '0' && *s <= '9') {
            if (m || *s != '0') digits++;
            if (digits <= 19) m = m * 10 + (uint64_t)(*s - '0');
            mantissa_digits++;
            frac++;
            s++;
        }
    }
    if (mantissa_digits == 0) return -1;
    int e = 0;
    if (s < q && (*s == 'e' || *s == 'E')) {
        s++;
        int eneg = 0;
        if (s < q && (*s == '+' || *s == '-')) eneg = *s++ == '-';
        if (s == q) return -1;
        while (s < q && *s >= '0' && *s <= '9') {
            if (e < 100000) e = e * 10 + (*s - '0');
            s++;
        }
        if (eneg) e = -e;
    }
    if (s != q) return -1;
    int e10 = e - frac;
    if (digits <= 15 && e10 >= -22 && e10 <= 22) {
        /* m < 10^15 < 2^53 and 10^|e10| are exact doubles: one correctly rounded operation */
        double x = (double)m;
        x = e10 < 0 ? x / POW10[-e10] : x * POW10[e10];
        *out = neg ? -x : x;
        return 0;
    }
    char tmp[64];
    size_t n = (size_t)(q - p);
    if (n >= sizeof tmp) return -1;
    memcpy(tmp, p, n);
    tmp[n] = 0;
    char *stop;
    double x = strtod(tmp, &stop);
    if (stop != tmp + n) return -1; /* (a locale whose decimal point is not '.') */
    *out = x;
    return 0;
}

/* One face index field [p, q): [+-] 1..15 digits. */
static int parse_index(const unsigned char *p, const unsigned char *q, int64_t *out) {
    int neg = 0;
    if (p < q && (*p == '+' || *p == '-')) neg = *p++ == '-';
    if (q - p < 1 || q - p > 15) return -1;
    int64_t v = 0;
    for (; p < q; p++) {
        if (*p < '0' || *p > '9') return -1;
        v = v * 10 + (*p - '0');
    }
    *out = neg ? -v : v;
    return 0;
}

typedef struct {
    Py_ssize_t v, vt, vn, f, corners;
    int k; /* corner layout: fields per corner (0: no face yet) */
} counts_t;

/* The first pass: line counts and the corner layout. -1: a layout left to the numpy reader. */
static int count_lines(const unsigned char *buf, Py_ssize_t len, counts_t *c) {
    const unsigned char *p = buf, *end = buf + len;
    memset(c, 0, sizeof *c);
    if (memchr(buf, '\\', (size_t)len)) return -1; /* line continuations */
    while (p < end) {
        const unsigned char *nl = memchr(p, '\n', (size_t)(end - p));
        const unsigned char *eol = nl ? nl : end;
        /* an indented line (a CRLF file's empty line, a lone \r, is none) */
        if (eol > p && is_ws(p[0]) && !(p[0] == '\r' && eol == p + 1)) return -1;
        switch (line_kind(p, end)) {
        case V: c->v++; break;
        case VT: c->vt++; break;
        case VN: c->vn++; break;
        case F: {
            c->f++;
            const unsigned char *s = p + 1;
            while (s < eol) {
                while (s < eol && is_ws(*s)) s++;
                if (s == eol) break;
                int slashes = 0;
                while (s < eol && !is_ws(*s)) slashes += *s++ == '/';
                if (slashes > 2) return -1;
                if (c->k == 0) c->k = slashes + 1;
                else if (c->k != slashes + 1) return -1;
                c->corners++;
            }
            break;
        }
        default: break;
        }
        p = eol + 1;
    }
    return 0;
}

/* Parses the numbers of one v / vt / vn line into out[0..width): at least width numbers,
 * every one a decimal (the extra ones are checked, not kept, as the numpy reader does). */
static int vector_line(const unsigned char *s, const unsigned char *eol, double *out, int width) {
    int n = 0;
    while (s < eol) {
        while (s < eol && is_ws(*s)) s++;
        if (s == eol) break;
        const unsigned char *t = s;
        while (t < eol && !is_ws(*t)) t++;
        double x;
        if (parse_double(s, t, &x) < 0) return -1;
        if (n < width) out[n] = x;
        n++;
        s = t;
    }
    return n >= width ? 0 : -1;
}

typedef struct {
    double *v, *vt, *vn;
    int64_t *corners, *sizes;
    Py_ssize_t base[3]; /* v, vt, vn lines before the buffer (a later part of a file: relative indices count back over them) */
} outputs_t;

/* The second pass. Corner fields become 0-based indices the way the numpy reader makes
 * them: i > 0 is i - 1, i < 0 counts back from the elements defined before the line,
 * 0 (and the empty middle field of v//n) is -1. */
static int fill_lines(const unsigned char *buf, Py_ssize_t len, const counts_t *c, outputs_t *o) {
    const unsigned char *p = buf, *end = buf + len;
    Py_ssize_t nv = 0, nvt = 0, nvn = 0, nf = 0, nc = 0;
    while (p < end) {
        const unsigned char *nl = memchr(p, '\n', (size_t)(end - p));
        const unsigned char *eol = nl ? nl : end;
        switch (line_kind(p, end)) {
        case V:
            if (nv >= c->v || vector_line(p + 1, eol, o->v + 3 * nv, 3) < 0) return -1;
            nv++;
            break;
        case VT:
            if (nvt >= c->vt || vector_line(p + 2, eol, o->vt + 2 * nvt, 2) < 0) return -1;
            nvt++;
            break;
        case VN:
            if (nvn >= c->vn || vector_line(p + 2, eol, o->vn + 3 * nvn, 3) < 0) return -1;
            nvn++;
            break;
        case F: {
            if (nf >= c->f) return -1;
            const Py_ssize_t before[3] = {o->base[0] + nv, o->base[1] + nvt, o->base[2] + nvn};
            int64_t corners = 0;
            const unsigned char *s = p + 1;
            while (s < eol) {
                while (s < eol && is_ws(*s)) s++;
                if (s == eol) break;
                const unsigned char *t = s;
                while (t < eol && !is_ws(*t)) t++;
                if (nc >= c->corners) return -1;
                int64_t *row = o->corners + (Py_ssize_t)c->k * nc;
                for (int j = 0; j < c->k; j++) {
                    const unsigned char *u = s;
                    while (u < t && *u != '/') u++;
                    int64_t i = 0;
                    if (!(u == s && c->k == 3 && j == 1) && parse_index(s, u, &i) < 0) return -1;
                    row[j] = i < 0 ? (int64_t)before[j] + i : i - 1;
                    s = u < t ? u + 1 : u;
                }
                if (s != t) return -1;
                corners++;
                nc++;
                s = t;
            }
            if (corners < 3) return -1; /* (the numpy reader names it) */
            o->sizes[nf++] = corners;
            break;
        }
        default: break;
        }
        p = eol + 1;
    }
    return nv == c->v && nvt == c->vt && nvn == c->vn && nf == c->f && nc == c->corners ? 0 : -1;
}

static PyObject *objscan_count(PyObject *self, PyObject *args) {
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "y*", &data)) return NULL;
    counts_t c;
    int rc;
    Py_BEGIN_ALLOW_THREADS rc = count_lines(data.buf, data.len, &c);
    Py_END_ALLOW_THREADS PyBuffer_Release(&data);
    if (rc < 0) Py_RETURN_NONE;
    return Py_BuildValue("(nnnnni)", c.v, c.vt, c.vn, c.f, c.corners, c.k);
}

/* A writable C-contiguous buffer of at least `need` bytes. */
static int out_buffer(PyObject *obj, Py_buffer *view, Py_ssize_t need) {
    if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0) return -1;
    if (view->len < need) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_ValueError, "objscan.fill: an output array is smaller than the counts");
        return -1;
    }
    return 0;
}

static PyObject *objscan_fill(PyObject *self, PyObject *args) {
    Py_buffer data;
    PyObject *objs[5];
    counts_t c;
    Py_ssize_t base[3] = {0, 0, 0};
    if (!PyArg_ParseTuple(args, "y*(nnnnni)OOOOO|(nnn)", &data, &c.v, &c.vt, &c.vn, &c.f, &c.corners, &c.k, &objs[0], &objs[1], &objs[2],
                          &objs[3], &objs[4], &base[0], &base[1], &base[2]))
        return NULL;
    if (c.k < 1 || c.k > 3 || base[0] < 0 || base[1] < 0 || base[2] < 0 || c.v < 0 || c.vt < 0 || c.vn < 0 || c.f < 0 || c.corners < 0) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "objscan.fill: bad counts");
        return NULL;
    }
    const Py_ssize_t need[5] = {24 * c.v, 16 * c.vt, 24 * c.vn, 8 * (Py_ssize_t)c.k * c.corners, 8 * c.f};
    Py_buffer views[5];
    int got = 0;
    for (; got < 5; got++)
        if (out_buffer(objs[got], &views[got], need[got]) < 0) break;
    PyObject *result = NULL;
    if (got == 5) {
        outputs_t o = {views[0].buf, views[1].buf, views[2].buf, views[3].buf, views[4].buf, {base[0], base[1], base[2]}};
        int rc;
        Py_BEGIN_ALLOW_THREADS rc = fill_lines(data.buf, data.len, &c, &o);
        Py_END_ALLOW_THREADS result = PyBool_FromLong(rc == 0);
    }
    for (int i = 0; i < got; i++) PyBuffer_Release(&views[i]);
    PyBuffer_Release(&data);
    return result;
}

/* Element lines a triangle mesh has no use for (polylines, points, free-form), so that the
 * reader can say it ignored them: per kind, (lines, the first one's 1-based number or 0). */
static const char *const IGNORED[] = {"l", "p", "curv", "curv2", "surf"};
enum { N_IGNORED = sizeof IGNORED / sizeof IGNORED[0] };

static PyObject *objscan_ignored(PyObject *self, PyObject *args) {
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "y*", &data)) return NULL;
    Py_ssize_t count[N_IGNORED] = {0}, first[N_IGNORED] = {0};
    Py_BEGIN_ALLOW_THREADS;
    const unsigned char *p = data.buf, *end = p + data.len;
    Py_ssize_t line = 0;
    while (p < end) {
        const unsigned char *nl = memchr(p, '\n', (size_t)(end - p));
        const unsigned char *eol = nl ? nl : end;
        line++;
        if (*p == 'l' || *p == 'p' || *p == 'c' || *p == 's') {
            for (int k = 0; k < N_IGNORED; k++) {
                size_t n = strlen(IGNORED[k]);
                if ((size_t)(eol - p) > n && memcmp(p, IGNORED[k], n) == 0 && is_ws(p[n])) {
                    if (!count[k]++) first[k] = line;
                    break;
                }
            }
        }
        p = eol + 1;
    }
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&data);
    PyObject *out = PyTuple_New(N_IGNORED);
    if (!out) return NULL;
    for (int k = 0; k < N_IGNORED; k++) {
        PyObject *item = Py_BuildValue("(snn)", IGNORED[k], count[k], first[k]);
        if (!item) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, k, item);
    }
    return out;
}

/* Polygons whose fan from the first corner folds over (meshfile._concave_note says why this
 * test): a fan triangle whose normal points against the polygon's vector area. Arguments: the
 * vertices (n, 3) float64, the corner rows (corners, k) int64 whose first column indexes them
 * (checked in range by the caller, and here), the corners per face. (folded faces, the first one
 * or -1). */
static PyObject *objscan_folded(PyObject *self, PyObject *args) {
    Py_buffer vb, ib, sb;
    int k;
    if (!PyArg_ParseTuple(args, "y*y*iy*", &vb, &ib, &k, &sb)) return NULL;
    Py_ssize_t nv = vb.len / 24, nc = k > 0 ? ib.len / (8 * (Py_ssize_t)k) : 0, nf = sb.len / 8;
    const double *v = vb.buf;
    const int64_t *idx = ib.buf, *sizes = sb.buf;
    Py_ssize_t folded = 0, first = -1;
    int bad = k < 1;
    Py_BEGIN_ALLOW_THREADS;
    Py_ssize_t at = 0;
    for (Py_ssize_t f = 0; f < nf && !bad; f++) {
        int64_t c = sizes[f];
        if (c < 3 || at + c > nc) {
            bad = 1;
            break;
        }
        if (c > 3) {
            for (int64_t j = 0; j < c; j++)
                if (idx[(at + j) * k] < 0 || idx[(at + j) * k] >= nv) bad = 1;
            if (bad) break;
            const double *p0 = v + 3 * idx[at * k];
            double area[3] = {0, 0, 0};
            for (int pass = 0; pass < 2; pass++) {
                int fold = 0;
                for (int64_t j = 1; j + 1 < c; j++) {
                    const double *p1 = v + 3 * idx[(at + j) * k], *p2 = v + 3 * idx[(at + j + 1) * k];
                    double e[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
                    double g[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
                    double x[3] = {e[1] * g[2] - e[2] * g[1], e[2] * g[0] - e[0] * g[2], e[0] * g[1] - e[1] * g[0]};
                    if (pass == 0) {
                        area[0] += x[0], area[1] += x[1], area[2] += x[2];
                        continue;
                    }
                    double d = x[0] * area[0] + x[1] * area[1] + x[2] * area[2];
                    double xx = x[0] * x[0] + x[1] * x[1] + x[2] * x[2], aa = area[0] * area[0] + area[1] * area[1] + area[2] * area[2];
                    if (d < 0 && d * d > 1e-18 * xx * aa) fold = 1;
                }
                if (pass == 1 && fold) {
                    if (!folded++) first = f;
                }
            }
        }
        at += c;
    }
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&vb);
    PyBuffer_Release(&ib);
    PyBuffer_Release(&sb);
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "objscan.folded: corners and sizes do not fit the vertices");
        return NULL;
    }
    return Py_BuildValue("(nn)", folded, first);
}

static PyMethodDef methods[] = {
    {"ignored", objscan_ignored, METH_VARARGS,
     "ignored(data) -> ((kind, lines, first line or 0), ...) of the OBJ element lines a triangle mesh ignores (l, p, curv, curv2, surf)"},
    {"folded", objscan_folded, METH_VARARGS,
     "folded(v, corners, k, sizes) -> (polygons whose fan from the first corner folds over, the first one or -1)"},
    {"count", objscan_count, METH_VARARGS,
     "count(data) -> (v, vt, vn, f, corners, k) lines and face corners of an OBJ file, or None for a layout left to numpy"},
    {"fill", objscan_fill, METH_VARARGS,
     "fill(data, counts, v, vt, vn, corners, sizes, base=(0, 0, 0)) -> True when every line parsed (False: leave it to numpy); "
     "base: the v, vt, vn lines of the file before data (data a later part of it, from a line start)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_objscan", "OBJ scanning in C (service/scene/meshfile.py)", -1, methods};

PyMODINIT_FUNC PyInit__objscan(void) { return PyModule_Create(&module); }
