/*
 * What the BVH builder (_build.c) and the refit (_refit.c) compute alike, so that a refit
 * tree's lanes and boxes are the builder's to the bit: float boxes, the float/int32 bit
 * casts, the lane data of a triangle, a parallelogram and a sphere (the packet rows of
 * kernels/layout/bvh.py through bvh_layout.h; row stride W, lane l; ids are the caller's),
 * and the buffer-protocol checks of their Python arguments.
 * Include after Python.h, math.h, stdint.h, string.h and bvh_layout.h.
 */
#ifndef CLFARM_BVH_LANES_H
#define CLFARM_BVH_LANES_H

typedef struct {
    float lo[3], hi[3];
} Box;

static inline int32_t as_i32(float f) { int32_t i; memcpy(&i, &f, 4); return i; }
static inline float as_f32(int32_t i) { float f; memcpy(&f, &i, 4); return f; }

static inline void box_empty(Box *b) {
    for (int a = 0; a < 3; a++) { b->lo[a] = INFINITY; b->hi[a] = -INFINITY; }
}
static inline void box_grow(Box *b, const Box *c) {
    for (int a = 0; a < 3; a++) {
        if (c->lo[a] < b->lo[a]) b->lo[a] = c->lo[a];
        if (c->hi[a] > b->hi[a]) b->hi[a] = c->hi[a];
    }
}
/* Half the surface area (the SAH's measure); 0 for an empty box. */
static inline double box_area(const Box *b) {
    double dx = (double)b->hi[0] - b->lo[0], dy = (double)b->hi[1] - b->lo[1], dz = (double)b->hi[2] - b->lo[2];
    if (dx < 0 || dy < 0 || dz < 0) return 0.0;
    return dx * dy + dy * dz + dz * dx;
}

/* 2 |p1 + p3 - p0 - p2|_1 of a parallelogram (0 when its float corners close exactly),
 * rounded up: the slack its edge tolerance gets for the far edges, whose lines the
 * device takes through p0 + e1 and p0 + e2 instead of through p2
 * (kernels/geometry/parallelogram_intersector.cl). */
static float closure_slack(const float *a, const float *b) {
    double sum = 0.0;
    for (int k = 0; k < 3; k++)
        sum += fabs(((double)a[3 + k] + (double)b[6 + k]) - ((double)a[k] + (double)a[6 + k]));
    float f = (float)(2.0 * sum);
    if ((double)f < 2.0 * sum) f = nextafterf(f, INFINITY);
    return f;
}

/* A sphere's lane: centre, |radius|, the tolerance base r (r + max |c|). s: cx cy cz r. */
static inline void lane_sphere(float *pk, int W, int l, const float *s) {
    float r = fabsf(s[3]);
    float m = fmaxf(fabsf(s[0]), fmaxf(fabsf(s[1]), fabsf(s[2])));
    for (int a = 0; a < 3; a++) pk[(SPH_C_X_ROW + a) * W + l] = s[a];
    pk[SPH_RADIUS_ROW * W + l] = r;
    pk[SPH_TOLBASE_ROW * W + l] = r * (r + m);
}

/* A triangle's lane: v0, e1 = v1 - v0, e2 = v2 - v0. v: its 9 floats. */
static inline void lane_triangle(float *pk, int W, int l, const float *v) {
    for (int a = 0; a < 3; a++) {
        pk[(TRI_V0_X_ROW + a) * W + l] = v[a];
        pk[(TRI_E1_X_ROW + a) * W + l] = v[3 + a] - v[a];
        pk[(TRI_E2_X_ROW + a) * W + l] = v[6 + a] - v[a];
    }
}

/* A parallelogram's lane from its two triangles a (p0 p1 p2) and b (p0 p2 p3). */
static inline void lane_parallelogram(float *pk, int W, int l, const float *a, const float *b) {
    for (int k = 0; k < 3; k++) {
        pk[(PAR_P0_X_ROW + k) * W + l] = a[k];
        pk[(PAR_E1_X_ROW + k) * W + l] = a[3 + k] - a[k]; /* e1 = p1 - p0, as triangle a's */
        pk[(PAR_E2_X_ROW + k) * W + l] = b[6 + k] - b[k]; /* e2 = p3 - p0, as triangle b's */
    }
    pk[PAR_DK_ROW * W + l] = closure_slack(a, b);
}

/* A C-contiguous float32 buffer argument (writable if asked), or -1 with a TypeError naming it. */
static int get_float_buffer(PyObject *obj, Py_buffer *view, const char *what, int writable) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (view->itemsize != 4 || (view->format && strcmp(view->format, "f") != 0 && strcmp(view->format, "<f") != 0 && strcmp(view->format, "=f") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous float32 buffer", what);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

#endif
