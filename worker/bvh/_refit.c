/*
 * clfarm BVH refit: a tree that _build.c wrote, moved to new vertex positions without
 * building it again (worker/bvh/refit.py is the manual).
 *
 *   refit(nodes, prims, root, packet_width, triangles, spheres, nodes_out, prims_out, sphere_boxes=None)
 *     nodes, prims:   the source tree's float32 buffers (read only; prims: its packets, without the
 *                     record words a tree with record lanes has after them)
 *     triangles:      float32, n*9 values: the new frame's triangles, same count and order
 *     spheres:        float32, m*4 values: the new frame's spheres (cx cy cz r), same count and order
 *     nodes_out, prims_out: writable float32 buffers of the sources' sizes
 *     sphere_boxes:   None, or float32 m*6 (lo xyz, hi xyz): the builder's boxes of the sphere tree's
 *                     primitives; given, a record lane (ellipsoid, moving sphere or triangle segment,
 *                     disk) keeps its lane words and takes its box from them (its record, after the
 *                     packets, is the caller's to write: worker/bvh/refit.py); without them a record
 *                     lane is refused
 *   The node order, the child references, the leaf codes and the primitive order within
 *   every leaf are the source's; every lane's primitive data (triangle v0 e1 e2,
 *   parallelogram p0 e1 e2 dk, sphere centre, radius, tolerance base) is computed again
 *   from the new vertices exactly as _build.c's write_lane computes it, and every child
 *   box bottom-up: a leaf's from its primitives' boxes (as build_tree's refs), an inner
 *   child's as the union of its own children's. Nodes are visited from the last to the
 *   first: the builder gives children larger indices than their parents.
 *   Returns a dict: prim_spans, node_spans (bytes of int64 pairs: the [start, end) float
 *   ranges of prims_out and nodes_out that differ from the source's, merged), and
 *   counters (packets_changed, nodes_changed, leaves, lanes).
 *
 *   sah_cost(nodes, root, packet_width, packet_cost) -> float
 *     The tree's SAH cost in the builder's units: a node test costs 1, a leaf packet
 *     packet_cost, each weighted by its box's surface area relative to the root's.
 *
 *   check_leaves(leaves, prims, packet_width, triangles, spheres) -> None
 *     A fetched (untrusted) tree's leaves against this process's geometry, as
 *     worker/bvh/prepared.py's numpy check does it, in one pass: leaves are the reachable
 *     leaf references (int32, passed as float32 bits); every leaf's kind known, its packets
 *     inside prims, every lane's primitive id in range and its rows (triangle v0 e1 e2,
 *     parallelogram p0 e1 e2, sphere centre and |radius|) equal to the bit to those the
 *     geometry gives. A failure is a ValueError with the numpy check's message.
 *
 *   check_tree(nodes, root, max_depth) -> bytes
 *     A fetched (untrusted) tree's inner nodes, as prepared.py's numpy _tree_leaves checks
 *     them: every child reference of every node in range, each node the child of at most one
 *     node and the root of none (so the reachable nodes form a tree: no cycles), no deeper
 *     than max_depth levels, and every box value of every reachable node finite (a NaN or
 *     inf box is refused; the builder writes lo 1, hi -1 in an empty slot). Returns the reachable leaf
 *     references (int32 bytes, level by level as the numpy walk finds them).

 *   alias_fill(scaled, keep, alias) -> None
 *     The loop of Vose's alias construction (worker/scene_compile.py: alias_table), the same
 *     steps in the same order as its Python fallback, so the table is the same to the bit:
 *     scaled (float64, pmf * n / total, overwritten), keep (float64) and alias (int32) of n,
 *     filled where the loop sets them (the caller initialises them: 1.0 and i).
 *
 * One pass over the nodes and one over the lanes, on the calling thread, without the GIL.
 * The tree is checked as it is read (child references, leaf codes, primitive ids in
 * range; record lanes only with their boxes): a tree that is not the builder's is a ValueError, not a fault.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "bvh_layout.h"
#include "bvh_lanes.h"
#define WIDE BVH_WIDE
#define NODE_FLOATS BVH_NODE_FLOATS
#define EMPTY_REF ((int32_t)BVH_EMPTY_REF)

static const int LO_ROW[3] = {BVH_NODE_LO_X, BVH_NODE_LO_Y, BVH_NODE_LO_Z};
static const int HI_ROW[3] = {BVH_NODE_HI_X, BVH_NODE_HI_Y, BVH_NODE_HI_Z};

static inline void box_point(Box *b, const float *p) {
    for (int a = 0; a < 3; a++) {
        if (p[a] < b->lo[a]) b->lo[a] = p[a];
        if (p[a] > b->hi[a]) b->hi[a] = p[a];
    }
}

static inline void slot_box(const float *nd, int c, Box *b) {
    for (int a = 0; a < 3; a++) { b->lo[a] = nd[LO_ROW[a] + c]; b->hi[a] = nd[HI_ROW[a] + c]; }
}
static inline void set_slot_box(float *nd, int c, const Box *b) {
    for (int a = 0; a < 3; a++) { nd[LO_ROW[a] + c] = b->lo[a]; nd[HI_ROW[a] + c] = b->hi[a]; }
}
static inline int32_t child_ref(const float *nd, int c) { return as_i32(nd[BVH_NODE_CHILD + c]); }

/* The union of a node's child boxes: the box its parent holds for it. */
static void node_box(const float *nd, Box *b) {
    box_empty(b);
    for (int c = 0; c < WIDE; c++) {
        if (child_ref(nd, c) == EMPTY_REF) continue;
        Box x;
        slot_box(nd, c, &x);
        box_grow(b, &x);
    }
}

/* (kind, packets, first float) of a leaf reference: build.py's decode_leaf. */
static void decode_leaf(int32_t ref, int W, int *kind, int *packets, int64_t *first) {
    uint32_t code = (uint32_t)~ref & 0x7FFFFFFFu;
    *kind = (int)(code >> LEAF_KIND_SHIFT);
    *packets = (int)((code >> LEAF_PACKETS_SHIFT) & (LEAF_MAX_PACKETS - 1)) + 1;
    *first = (int64_t)2 * W * (int64_t)(code & ((1u << LEAF_OFFSET_BITS) - 1u));
}

static inline int leaf_rows(int kind) { return kind == LEAF_TRI ? TRI_ROWS : kind == LEAF_PAR ? PAR_ROWS : SPH_ROWS; }

typedef struct {
    const float *nodes, *prims; /* the source tree */
    float *nodes_out, *prims_out;
    int64_t n_nodes, n_prims;   /* floats of prims */
    int W;
    const float *tris, *sph;
    int64_t nt, ns;
    const float *boxes;         /* ns*6 or NULL: the sphere tree's primitive boxes (record lanes) */
    uint8_t *dirty;             /* per 2W-float unit of prims */
    int64_t leaves, lanes, packets_changed;
    const char *error;
} Refit;

/* Lane l of packet pk again from the new geometry (the lane's ids are the source's),
 * growing `box` by its primitive's box. _build.c's write_lane and build_tree's ref boxes. */
static void refit_lane(Refit *R, int kind, float *pk, int l, Box *box) {
    const int W = R->W;
    if (kind == LEAF_SPH) {
        int32_t id = as_i32(pk[SPH_ID_ROW * W + l]);
        if (pk[SPH_RADIUS_ROW * W + l] < 0.0f && !R->boxes) { R->error = "a record lane (ellipsoid, moving or disk primitive)"; return; }
        if (id < 0 || id >= R->ns) { R->error = "a sphere id out of range"; return; }
        if (pk[SPH_RADIUS_ROW * W + l] < 0.0f) {
            const float *b = R->boxes + (int64_t)id * 6; /* its lane words (the record's offset) stay */
            for (int a = 0; a < 3; a++) {
                if (b[a] < box->lo[a]) box->lo[a] = b[a];
                if (b[3 + a] > box->hi[a]) box->hi[a] = b[3 + a];
            }
            return;
        }
        const float *s = R->sph + (int64_t)id * 4;
        float r = fabsf(s[3]);
        lane_sphere(pk, W, l, s);
        for (int a = 0; a < 3; a++) {
            float lo = nextafterf(s[a] - r, -INFINITY), hi = nextafterf(s[a] + r, INFINITY);
            if (lo < box->lo[a]) box->lo[a] = lo;
            if (hi > box->hi[a]) box->hi[a] = hi;
        }
    } else if (kind == LEAF_TRI) {
        int32_t id = as_i32(pk[TRI_ID_ROW * W + l]);
        if (id < 0 || id >= R->nt) { R->error = "a triangle id out of range"; return; }
        const float *v = R->tris + (int64_t)id * 9;
        lane_triangle(pk, W, l, v);
        for (int c = 0; c < 3; c++) box_point(box, v + 3 * c);
    } else {
        int32_t ia = as_i32(pk[PAR_IDA_ROW * W + l]), ib = as_i32(pk[PAR_IDB_ROW * W + l]);
        if (ia < 0 || ia >= R->nt || ib < 0 || ib >= R->nt) { R->error = "a parallelogram's triangle id out of range"; return; }
        const float *a = R->tris + (int64_t)ia * 9, *b = R->tris + (int64_t)ib * 9;
        lane_parallelogram(pk, W, l, a, b);
        for (int c = 0; c < 3; c++) box_point(box, a + 3 * c); /* p0 p1 p2, then p3 */
        box_point(box, b + 6);
    }
}

/* A leaf's packets again (in prims_out, a copy of the source's) and its box. */
static void refit_leaf(Refit *R, int32_t ref, Box *box) {
    int kind, packets;
    int64_t first;
    decode_leaf(ref, R->W, &kind, &packets, &first);
    box_empty(box);
    if (kind > LEAF_PAR) { R->error = "a leaf of unknown kind"; return; }
    const int rows = leaf_rows(kind);
    const int64_t size = (int64_t)rows * R->W;
    if (first + packets * size > R->n_prims) { R->error = "a leaf reaches past the primitives"; return; }
    for (int p = 0; p < packets && !R->error; p++) {
        const int64_t at = first + p * size;
        float *pk = R->prims_out + at;
        for (int l = 0; l < R->W && !R->error; l++) refit_lane(R, kind, pk, l, box);
        if (memcmp(pk, R->prims + at, (size_t)size * sizeof(float)) != 0) {
            R->packets_changed++;
            for (int64_t u = at / (2 * R->W); u < (at + size) / (2 * R->W); u++) R->dirty[u] = 1;
        }
    }
    R->leaves++;
    R->lanes += (int64_t)packets * R->W;
}

/* The [start, end) ranges (in floats, `unit` floats per flag) of the set flags, merged. */
static PyObject *spans(const uint8_t *flag, int64_t n, int64_t unit) {
    int64_t count = 0;
    for (int64_t i = 0; i < n; i++) count += flag[i] && (i == 0 || !flag[i - 1]);
    PyObject *out = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)(count * 2 * (int64_t)sizeof(int64_t)));
    if (!out) return NULL;
    int64_t *v = (int64_t *)PyBytes_AS_STRING(out), k = 0;
    for (int64_t i = 0; i < n; i++) {
        if (!flag[i] || (i > 0 && flag[i - 1])) continue;
        int64_t j = i;
        while (j < n && flag[j]) j++;
        v[k++] = i * unit;
        v[k++] = j * unit;
    }
    return out;
}

static PyObject *py_refit(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"nodes", "prims", "root", "packet_width", "triangles", "spheres", "nodes_out", "prims_out", "sphere_boxes", NULL};
    PyObject *obj[7] = {NULL};
    int root, width;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OOiiOOOO|O", kwlist, &obj[0], &obj[1], &root, &width, &obj[2], &obj[3], &obj[4], &obj[5],
                                     &obj[6]))
        return NULL;
    if (width != 4 && width != 8) return PyErr_Format(PyExc_ValueError, "packet_width must be 4 or 8");
    static const char *names[7] = {"nodes", "prims", "triangles", "spheres", "nodes_out", "prims_out", "sphere_boxes"};
    const int n_obj = obj[6] != NULL && obj[6] != Py_None ? 7 : 6;
    Py_buffer v[7];
    int got = 0;
    for (; got < n_obj; got++)
        if (get_float_buffer(obj[got], &v[got], names[got], got == 4 || got == 5) < 0) break;
    PyObject *result = NULL;
    if (got < n_obj) goto done;
    if (n_obj == 7 && v[6].len != v[3].len / 16 * 24) {
        PyErr_Format(PyExc_ValueError, "refit: sphere_boxes must hold 6 floats per sphere");
        goto done;
    }
    const int64_t nn_f = v[0].len / 4, np_f = v[1].len / 4;
    if (nn_f % NODE_FLOATS || np_f % (2 * width) || v[2].len % 36 || v[3].len % 16) {
        PyErr_Format(PyExc_ValueError, "refit: nodes, prims, triangles or spheres are not whole records");
        goto done;
    }
    if (v[4].len != v[0].len || v[5].len != v[1].len) {
        PyErr_Format(PyExc_ValueError, "refit: nodes_out and prims_out must be the sizes of nodes and prims");
        goto done;
    }
    Refit R = {0};
    R.nodes = (const float *)v[0].buf;
    R.prims = (const float *)v[1].buf;
    R.nodes_out = (float *)v[4].buf;
    R.prims_out = (float *)v[5].buf;
    R.n_nodes = nn_f / NODE_FLOATS;
    R.n_prims = np_f;
    R.W = width;
    R.tris = (const float *)v[2].buf;
    R.sph = (const float *)v[3].buf;
    R.nt = v[2].len / 36;
    R.ns = v[3].len / 16;
    R.boxes = n_obj == 7 ? (const float *)v[6].buf : NULL;
    if (root >= 0 && root >= R.n_nodes) {
        PyErr_Format(PyExc_ValueError, "refit: the root is not a node of the tree");
        goto done;
    }
    const int64_t units = np_f / (2 * width);
    R.dirty = (uint8_t *)calloc((size_t)(units > 0 ? units : 1), 1);
    uint8_t *node_dirty = (uint8_t *)calloc((size_t)(R.n_nodes > 0 ? R.n_nodes : 1), 1);
    int64_t nodes_changed = 0;
    if (!R.dirty || !node_dirty) {
        free(R.dirty);
        free(node_dirty);
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    memcpy(R.prims_out, R.prims, (size_t)np_f * sizeof(float));
    memcpy(R.nodes_out, R.nodes, (size_t)nn_f * sizeof(float));
    for (int64_t i = R.n_nodes - 1; i >= 0 && !R.error; i--) {
        float *nd = R.nodes_out + i * NODE_FLOATS;
        for (int c = 0; c < WIDE && !R.error; c++) {
            int32_t ref = child_ref(nd, c);
            if (ref == EMPTY_REF) continue;
            Box b;
            if (ref >= 0) {
                if (ref <= i || ref >= R.n_nodes) { R.error = "a child reference out of order (not the builder's tree)"; break; }
                node_box(R.nodes_out + (int64_t)ref * NODE_FLOATS, &b);
            } else {
                refit_leaf(&R, ref, &b);
            }
            set_slot_box(nd, c, &b);
        }
        if (memcmp(nd, R.nodes + i * NODE_FLOATS, NODE_FLOATS * sizeof(float)) != 0) { node_dirty[i] = 1; nodes_changed++; }
    }
    if (!R.error && root < 0 && root != EMPTY_REF) {
        Box b;
        refit_leaf(&R, root, &b);
    }
    Py_END_ALLOW_THREADS
    if (R.error) {
        PyErr_Format(PyExc_ValueError, "refit: %s", R.error);
    } else {
        PyObject *ps = spans(R.dirty, units, 2 * width), *ns = ps ? spans(node_dirty, R.n_nodes, NODE_FLOATS) : NULL;
        if (ps && ns)
            result = Py_BuildValue("{s:N,s:N,s:L,s:L,s:L,s:L}", "prim_spans", ps, "node_spans", ns, "packets_changed",
                                   (long long)R.packets_changed, "nodes_changed", (long long)nodes_changed, "leaves",
                                   (long long)R.leaves, "lanes", (long long)R.lanes);
        else {
            Py_XDECREF(ps);
            Py_XDECREF(ns);
        }
    }
    free(R.dirty);
    free(node_dirty);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

static PyObject *py_sah_cost(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"nodes", "root", "packet_width", "packet_cost", NULL};
    PyObject *nodes_obj;
    int root, width;
    double packet_cost = 1.0;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "Oii|d", kwlist, &nodes_obj, &root, &width, &packet_cost)) return NULL;
    Py_buffer v;
    if (get_float_buffer(nodes_obj, &v, "nodes", 0) < 0) return NULL;
    const int64_t nn = v.len / 4 / NODE_FLOATS;
    const float *nodes = (const float *)v.buf;
    double cost = 0.0;
    int kind, packets;
    int64_t first;
    if (root == EMPTY_REF) {
        cost = 0.0;
    } else if (root < 0) {
        decode_leaf(root, width, &kind, &packets, &first);
        cost = packet_cost * packets;
    } else if (root >= nn) {
        PyBuffer_Release(&v);
        return PyErr_Format(PyExc_ValueError, "sah_cost: the root is not a node of the tree");
    } else {
        Box rb;
        node_box(nodes + (int64_t)root * NODE_FLOATS, &rb);
        double sum = box_area(&rb); /* the root's own test */
        Py_BEGIN_ALLOW_THREADS
        for (int64_t i = 0; i < nn; i++) {
            const float *nd = nodes + i * NODE_FLOATS;
            for (int c = 0; c < WIDE; c++) {
                int32_t ref = child_ref(nd, c);
                if (ref == EMPTY_REF) continue;
                Box b;
                slot_box(nd, c, &b);
                double weight = 1.0;
                if (ref < 0) {
                    decode_leaf(ref, width, &kind, &packets, &first);
                    weight = packet_cost * packets;
                }
                sum += box_area(&b) * weight;
            }
        }
        Py_END_ALLOW_THREADS
        double area = box_area(&rb);
        cost = area > 0.0 ? sum / area : sum;
    }
    PyBuffer_Release(&v);
    return PyFloat_FromDouble(cost);
}

/* Whether rows row..row+2 of packet pk's lane l hold v[0..2], bit for bit. */
static inline int same3(const float *pk, int W, int l, int row, const float *v) {
    for (int a = 0; a < 3; a++)
        if (as_i32(pk[(row + a) * W + l]) != as_i32(v[a])) return 0;
    return 1;
}

/* One lane of a fetched leaf against the geometry (prepared.py's _check_packets): NULL or the error. */
static const char *check_lane(int kind, const float *pk, int W, int l, const float *tris, int64_t nt, const float *sph, int64_t ns) {
    static const char *bad_id = "a primitive id is out of range", *other = "its primitives are not this geometry's";
    float e[3];
    if (kind == LEAF_TRI) {
        int32_t id = as_i32(pk[TRI_ID_ROW * W + l]);
        if (id < 0 || id >= nt) return bad_id;
        const float *v = tris + (int64_t)id * 9;
        if (!same3(pk, W, l, TRI_V0_X_ROW, v)) return other;
        for (int a = 0; a < 3; a++) e[a] = v[3 + a] - v[a];
        if (!same3(pk, W, l, TRI_E1_X_ROW, e)) return other;
        for (int a = 0; a < 3; a++) e[a] = v[6 + a] - v[a];
        return same3(pk, W, l, TRI_E2_X_ROW, e) ? NULL : other;
    }
    if (kind == LEAF_PAR) {
        int32_t ia = as_i32(pk[PAR_IDA_ROW * W + l]), ib = as_i32(pk[PAR_IDB_ROW * W + l]);
        if (ia < 0 || ia >= nt || ib < 0 || ib >= nt) return bad_id;
        const float *a = tris + (int64_t)ia * 9, *b = tris + (int64_t)ib * 9;
        if (!same3(pk, W, l, PAR_P0_X_ROW, a)) return other;
        for (int k = 0; k < 3; k++) e[k] = a[3 + k] - a[k];
        if (!same3(pk, W, l, PAR_E1_X_ROW, e)) return other;
        for (int k = 0; k < 3; k++) e[k] = b[6 + k] - a[k]; /* (b's p3 - a's p0, as the numpy check) */
        return same3(pk, W, l, PAR_E2_X_ROW, e) ? NULL : other;
    }
    int32_t id = as_i32(pk[SPH_ID_ROW * W + l]);
    if (id < 0 || id >= ns) return bad_id;
    const float *c = sph + (int64_t)id * 4;
    if (!same3(pk, W, l, SPH_C_X_ROW, c)) return other;
    return as_i32(pk[SPH_RADIUS_ROW * W + l]) == as_i32(fabsf(c[3])) ? NULL : other;
}

static PyObject *py_check_leaves(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"leaves", "prims", "packet_width", "triangles", "spheres", NULL};
    PyObject *obj[4];
    int width;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OOiOO", kwlist, &obj[0], &obj[1], &width, &obj[2], &obj[3])) return NULL;
    if (width != 4 && width != 8 && width != 16) return PyErr_Format(PyExc_ValueError, "packet_width must be 4, 8 or 16");
    static const char *names[4] = {"leaves", "prims", "triangles", "spheres"};
    Py_buffer v[4];
    int got = 0;
    for (; got < 4; got++)
        if (get_float_buffer(obj[got], &v[got], names[got], 0) < 0) break;
    const char *error = NULL;
    if (got == 4) {
        const float *leaves = (const float *)v[0].buf, *prims = (const float *)v[1].buf;
        const float *tris = (const float *)v[2].buf, *sph = (const float *)v[3].buf;
        const int64_t n_leaves = v[0].len / 4, n_prims = v[1].len / 4, nt = v[2].len / 36, ns = v[3].len / 16;
        Py_BEGIN_ALLOW_THREADS
        for (int64_t i = 0; i < n_leaves && !error; i++) {
            int kind, packets;
            int64_t first;
            decode_leaf(as_i32(leaves[i]), width, &kind, &packets, &first);
            if (kind > LEAF_PAR) { error = "a leaf of unknown kind"; break; }
            const int64_t size = (int64_t)leaf_rows(kind) * width;
            if (first + packets * size > n_prims) { error = "a leaf reaches past the primitives"; break; }
            for (int p = 0; p < packets && !error; p++)
                for (int l = 0; l < width && !error; l++) error = check_lane(kind, prims + first + p * size, width, l, tris, nt, sph, ns);
        }
        Py_END_ALLOW_THREADS
        if (error) PyErr_Format(PyExc_ValueError, "prepared BVH: %s", error);
    }
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    if (got < 4 || error) return NULL;
    Py_RETURN_NONE;
}

/* The inner nodes of a fetched tree (prepared.py's _tree_leaves, plus finite boxes): NULL or the error.
   parents (n bytes, zeroed) and queue (n int32) are the caller's; leaves gets up to n * WIDE + 1 refs. */
static const char *walk_tree(const float *nodes, int64_t n, int32_t root, int max_depth, uint8_t *parents, int32_t *queue,
                             int32_t *leaves, int64_t *n_leaves) {
    *n_leaves = 0;
    if (root == EMPTY_REF) return NULL;
    if (root < 0) { leaves[(*n_leaves)++] = root; return NULL; }
    if (root >= n) return "root out of range";
    for (int64_t i = 0; i < n; i++)
        for (int c = 0; c < WIDE; c++) {
            int32_t ref = child_ref(nodes + i * NODE_FLOATS, c);
            if (ref < 0) continue;
            if (ref >= n) return "a child reference is out of range";
            if (parents[ref]++) return "the nodes do not form a tree";
        }
    if (parents[root]) return "the nodes do not form a tree";
    int64_t head = 0, tail = 0;
    queue[tail++] = root;
    for (int depth = 1; head < tail; depth++) {
        if (depth > max_depth) return "deeper than the traversal stack allows";
        for (int64_t end = tail; head < end; head++) {
            const float *nd = nodes + (int64_t)queue[head] * NODE_FLOATS;
            for (int a = 0; a < 6 * WIDE; a++) /* (an empty slot's too: the builder writes lo 1, hi -1 there) */
                if (!isfinite(nd[a])) return "a node box is not finite";
            for (int c = 0; c < WIDE; c++) {
                int32_t ref = child_ref(nd, c);
                if (ref == EMPTY_REF) continue;
                if (ref < 0) leaves[(*n_leaves)++] = ref;
                else queue[tail++] = ref; /* (each node queued once: it has one parent) */
            }
        }
    }
    return NULL;
}

static PyObject *py_check_tree(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"nodes", "root", "max_depth", NULL};
    PyObject *nodes_obj;
    int root, max_depth;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "Oii", kwlist, &nodes_obj, &root, &max_depth)) return NULL;
    Py_buffer v;
    if (get_float_buffer(nodes_obj, &v, "nodes", 0) < 0) return NULL;
    const int64_t n = v.len / 4 / NODE_FLOATS;
    if (v.len % (4 * NODE_FLOATS)) { PyBuffer_Release(&v); return PyErr_Format(PyExc_ValueError, "prepared BVH: bad array sizes"); }
    uint8_t *parents = calloc((size_t)n + 1, 1);
    int32_t *queue = malloc(((size_t)n + 1) * sizeof(int32_t));
    int32_t *leaves = malloc(((size_t)n * WIDE + 1) * sizeof(int32_t));
    PyObject *out = NULL;
    if (!parents || !queue || !leaves) PyErr_NoMemory();
    else {
        const char *error;
        int64_t n_leaves;
        Py_BEGIN_ALLOW_THREADS
        error = walk_tree((const float *)v.buf, n, (int32_t)root, max_depth, parents, queue, leaves, &n_leaves);
        Py_END_ALLOW_THREADS
        if (error) PyErr_Format(PyExc_ValueError, "prepared BVH: %s", error);
        else out = PyBytes_FromStringAndSize((const char *)leaves, (Py_ssize_t)(n_leaves * 4));
    }
    free(parents);
    free(queue);
    free(leaves);
    PyBuffer_Release(&v);
    return out;
}

/* Vose's alias construction (worker/scene_compile.py: alias_table, whose Python loop this is, step
   for step: the same stacks popped and pushed in the same order and the same double arithmetic, so
   the table's bits are the same). scaled: pmf * n / total (float64, consumed); keep, alias: out. */
static PyObject *py_alias_fill(PyObject *self, PyObject *args) {
    PyObject *obj[3];
    if (!PyArg_ParseTuple(args, "OOO", &obj[0], &obj[1], &obj[2])) return NULL;
    static const char *names[3] = {"scaled", "keep", "alias"};
    static const char *formats[3] = {"d", "d", "i"};
    Py_buffer v[3];
    int got = 0;
    for (; got < 3; got++) {
        if (PyObject_GetBuffer(obj[got], &v[got], PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) break;
        const char *f = v[got].format ? v[got].format : "B";
        if (f[0] == '<' || f[0] == '=') f++;
        const Py_ssize_t size = formats[got][0] == 'd' ? 8 : 4;
        if (v[got].itemsize != size || strcmp(f, formats[got]) != 0 || (got && v[got].len / size != v[0].len / 8)) {
            PyErr_Format(PyExc_TypeError, "%s must be a writable C-contiguous %s buffer of the pmf's length", names[got],
                         formats[got][0] == 'd' ? "float64" : "int32");
            PyBuffer_Release(&v[got]);
            break;
        }
    }
    int64_t *stack = NULL;
    if (got == 3) {
        const int64_t n = v[0].len / 8;
        stack = (int64_t *)malloc((size_t)(n > 0 ? n : 1) * 2 * sizeof(int64_t));
        if (!stack) PyErr_NoMemory();
    }
    if (stack) {
        double *scaled = (double *)v[0].buf, *keep = (double *)v[1].buf;
        int32_t *alias = (int32_t *)v[2].buf;
        const int64_t n = v[0].len / 8;
        int64_t *small = stack, *large = stack + n, ns = 0, nl = 0;
        Py_BEGIN_ALLOW_THREADS
        for (int64_t i = 0; i < n; i++) {
            if (scaled[i] < 1.0) small[ns++] = i;
            else if (scaled[i] >= 1.0) large[nl++] = i;
        }
        while (ns && nl) {
            const int64_t s = small[--ns], g = large[--nl];
            keep[s] = scaled[s];
            alias[s] = (int32_t)g;
            scaled[g] = (scaled[g] + scaled[s]) - 1.0;
            if (scaled[g] < 1.0) small[ns++] = g;
            else large[nl++] = g;
        }
        for (int64_t k = 0; k < ns; k++) keep[small[k]] = 1.0, alias[small[k]] = (int32_t)small[k];
        for (int64_t k = 0; k < nl; k++) keep[large[k]] = 1.0, alias[large[k]] = (int32_t)large[k];
        Py_END_ALLOW_THREADS
        free(stack);
    }
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    if (!stack) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"refit", (PyCFunction)(void (*)(void))py_refit, METH_VARARGS | METH_KEYWORDS,
     "refit(nodes, prims, root, packet_width, triangles, spheres, nodes_out, prims_out, sphere_boxes=None) -> dict"},
    {"sah_cost", (PyCFunction)(void (*)(void))py_sah_cost, METH_VARARGS | METH_KEYWORDS,
     "sah_cost(nodes, root, packet_width, packet_cost=1.0) -> float"},
    {"check_leaves", (PyCFunction)(void (*)(void))py_check_leaves, METH_VARARGS | METH_KEYWORDS,
     "check_leaves(leaves, prims, packet_width, triangles, spheres) -> None"},
    {"check_tree", (PyCFunction)(void (*)(void))py_check_tree, METH_VARARGS | METH_KEYWORDS,
     "check_tree(nodes, root, max_depth) -> bytes"},
    {"alias_fill", (PyCFunction)py_alias_fill, METH_VARARGS, "alias_fill(scaled, keep, alias) -> None"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_refit", "BVH refit, SAH cost, the check of a fetched tree's leaves and the lights' alias table (C).", -1, methods};

PyMODINIT_FUNC PyInit__refit(void) { return PyModule_Create(&module); }
