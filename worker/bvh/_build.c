/*
 * clfarm BVH builder: binned-SAH BVH2 over primitive boxes (all three axes,
 * `bins` bins, and at a node of triangles and parallelograms the split by kind
 * too; leaf cost in packets of W primitives, depth capped by falling back to
 * object-median splits), collapsed to an 8-wide BVH by the optimal
 * SAH dynamic programme of Ylitie et al. 2017, and flattened into the two
 * float32 buffers the device traverses (kernels/geometry/bvh_layout.cl
 * documents the layout; keep both in sync).
 *
 *   build(triangles, spheres, packet_width, max_leaf, bins, max_depth, packet_cost, pairs=None, small_tree=0, threads=1,
 *         sphere_boxes=None)
 *     triangles: buffer of float32, n*9 values (v0 v1 v2 per triangle)
 *     spheres:   buffer of float32, m*4 values (cx cy cz r per sphere)
 *     sphere_boxes: None, or buffer of float32, m*6 values (lo xyz, hi xyz): the boxes the
 *                sphere tree is built over instead of centre +- r (an ellipsoid's exact box)
 *     pairs:     buffer of int32, k*2 values: triangles (a, b) that form one
 *                parallelogram, a = (p0, p1, p2), b = (p0, p2, p3) (checked by
 *                worker/geometry.py; here only range and uniqueness). Each pair is
 *                one primitive of the triangle tree, the other triangles stay
 *                triangles; leaves hold one kind (a node that would be a leaf of
 *                both is split by kind).
 *     small_tree: a tree of at most this many primitives may be a single leaf (max_leaf
 *                is raised to its size; the SAH still decides)
 *     threads:   build on this many threads (the tree is the same whatever the count)
 *   returns a dict: nodes (bytearray, float32), prims (bytearray, float32),
 *     root (int), and statistics.
 *
 * O(n log n) on up to `threads` pthreads (see build_bvh2: bit-identical output for
 * any thread count), no numpy dependency (buffer protocol only).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* ---- device layout: kernels/layout/bvh.py, through the generated bvh_layout.h -- */
#include "bvh_layout.h"
#include "bvh_lanes.h"
#define WIDE BVH_WIDE
#define NODE_FLOATS BVH_NODE_FLOATS
#define CHILD_OFFSET BVH_CHILD_OFFSET
#define EMPTY_REF ((int32_t)BVH_EMPTY_REF)
#define LEAF_OFFSET_MAX ((1u << LEAF_OFFSET_BITS) - 1u)  /* kind 3 (all ones: EMPTY) is never made */
#define KIND_TRI LEAF_TRI
#define KIND_SPH LEAF_SPH
#define KIND_PAR LEAF_PAR
#define MAX_BINS 32

typedef struct {  /* a primitive reference, partitioned in place during the build */
    float lo[3], hi[3];
    int32_t prim;     /* triangle tree: >= 0 a triangle, < 0 the parallelogram ~prim */
} Ref;

typedef struct {
    Box box;
    int32_t left, right;  /* BVH2 children; -1 for leaves */
    int32_t start, count; /* the subtree's range in refs (every subtree is contiguous) */
    int32_t npar;         /* how many of them are parallelograms */
} Node2;

#define IS_LEAF2(n) ((n)->left < 0)

typedef struct {
    Ref *refs;
    Node2 *nodes;
    int64_t nnodes, cap;
    int width;      /* packet width W */
    int max_leaf;   /* primitives per leaf at most */
    int small_tree; /* trees of at most this many primitives may be one leaf */
    int par_each;   /* parallelograms cost a packet each in a leaf (trees beyond small_tree) */
    int bins;
    int max_depth;  /* BVH2 depth cap */
    double packet_cost; /* SAH cost of one leaf packet relative to one node test */
    int depth_seen;
    int64_t forced_median;
    int64_t kind_splits;   /* nodes split into their triangles and their parallelograms */
} Builder;

static inline void box_grow_ref(Box *b, const Ref *r) {
    for (int a = 0; a < 3; a++) {
        if (r->lo[a] < b->lo[a]) b->lo[a] = r->lo[a];
        if (r->hi[a] > b->hi[a]) b->hi[a] = r->hi[a];
    }
}

static inline double leaf_cost(const Builder *B, int64_t n) {
    /* SAH cost of the packets of an n-primitive leaf (a packet ~ one wide-node box test) */
    return B->packet_cost * (double)((n + B->width - 1) / B->width);
}

/* Leaves hold one kind: n primitives of which npar are parallelograms, both kinds
 * present, cost (about) a node and two leaves. */
static inline int is_mixed(int64_t n, int64_t npar) { return npar > 0 && npar < n; }
/* A leaf of parallelograms in a tree beyond small_tree costs a packet per parallelogram:
 * they are the walls, floors and box faces of a scene, big and flat, and a leaf of
 * several spans the room, which every ray in it enters first (entry distance 0) and
 * tests before the mesh. One wall per leaf has a flat box that the ordered traversal
 * culls once the ray has hit something nearer: the SAH's "a packet costs what it
 * culls" does not see that (terrain 100k, gold: 5 walls in one leaf were 8 % of the
 * render). The Cornell box alone (a small tree) keeps its one leaf of 3 packets. */
static inline double par_leaf_cost(const Builder *B, int64_t npar) {
    return B->par_each ? B->packet_cost * (double)npar : leaf_cost(B, npar);
}
static inline double leaf_cost2(const Builder *B, int64_t n, int64_t npar) {
    if (npar == n) return par_leaf_cost(B, n);
    if (!is_mixed(n, npar)) return leaf_cost(B, n);
    return 1.0 + leaf_cost(B, n - npar) + par_leaf_cost(B, npar);
}

static int ceil_log2(int64_t x) {
    int k = 0;
    while (((int64_t)1 << k) < x) k++;
    return k;
}

static int64_t new_node(Builder *B) {
    if (B->nnodes == B->cap) {
        int64_t cap = B->cap ? B->cap * 2 : 1024;
        Node2 *p = (Node2 *)realloc(B->nodes, (size_t)cap * sizeof(Node2));
        if (!p) return -1;
        B->nodes = p;
        B->cap = cap;
    }
    return B->nnodes++;
}

/* Object-median split along axis: quickselect on centroid (lo+hi). */
static void select_median(Ref *r, int64_t n, int64_t k, int axis) {
    int64_t lo = 0, hi = n - 1;
    while (lo < hi) {
        Ref *pv = &r[(lo + hi) / 2];
        float pivot = pv->lo[axis] + pv->hi[axis];
        int64_t i = lo, j = hi;
        while (i <= j) {
            while (r[i].lo[axis] + r[i].hi[axis] < pivot) i++;
            while (r[j].lo[axis] + r[j].hi[axis] > pivot) j--;
            if (i <= j) { Ref t = r[i]; r[i] = r[j]; r[j] = t; i++; j--; }
        }
        if (k <= j) hi = j;
        else if (k >= i) lo = i;
        else break;
    }
}

typedef struct { int64_t node, start, end; int depth; } Task;

/* ---- threads ------------------------------------------------------------------
 * The BVH2 does not depend on the order in which its nodes are built: a node's
 * split looks at its own range of refs only, and the ranges of siblings are
 * disjoint. So the build runs in parallel without changing the tree: the top
 * levels serially, each node's bounds and bins summed over per-thread slices
 * (min, max and counts: exact in any order), then the subtrees below `grain`
 * refs across the threads, each into its own node array, appended afterwards in
 * the order the serial phase met them (children keep larger indices than their
 * parents, which is all the collapse needs). The collapse then sees the same
 * tree whatever the thread count: the output buffers are bit-identical. */
#define MAX_THREADS 64
#define PAR_BIN_MIN 65536  /* nodes of at least this many refs bin across the threads */

typedef struct {
    const Builder *B;
    const Ref *refs;
    int64_t cnt;
    int pass;                 /* 0: bounds, 1: bins */
    const double *k;          /* pass 1: per-axis bin scale */
    const Box *cb;            /* pass 1: centroid bounds */
    /* per-slice results */
    Box bb, cbo;
    int64_t npar;
    Box bin_box[3][MAX_BINS];
    int64_t bin_cnt[3][MAX_BINS];
    int64_t lo, hi;
} Slice;

static void slice_bounds(Slice *s) {
    box_empty(&s->bb);
    box_empty(&s->cbo);
    s->npar = 0;
    for (int64_t i = s->lo; i < s->hi; i++) {
        const Ref *r = &s->refs[i];
        s->npar += r->prim < 0;
        box_grow_ref(&s->bb, r);
        for (int a = 0; a < 3; a++) {
            float c = r->lo[a] + r->hi[a];
            if (c < s->cbo.lo[a]) s->cbo.lo[a] = c;
            if (c > s->cbo.hi[a]) s->cbo.hi[a] = c;
        }
    }
}

static void slice_bins(Slice *s) {
    const int nb = s->B->bins;
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < nb; b++) { box_empty(&s->bin_box[a][b]); s->bin_cnt[a][b] = 0; }
    for (int64_t i = s->lo; i < s->hi; i++) {
        const Ref *r = &s->refs[i];
        for (int a = 0; a < 3; a++) {
            int b = (int)(((double)(r->lo[a] + r->hi[a]) - s->cb->lo[a]) * s->k[a]);
            if (b < 0) b = 0;
            if (b >= nb) b = nb - 1;
            s->bin_cnt[a][b]++;
            box_grow_ref(&s->bin_box[a][b], r);
        }
    }
}

static void *slice_main(void *arg) {
    Slice *s = (Slice *)arg;
    if (s->pass == 0) slice_bounds(s);
    else slice_bins(s);
    return NULL;
}

/* Run pass over refs[0..cnt) in `threads` slices (the calling thread takes the first). */
static void run_slices(Slice *sl, int threads, const Builder *B, const Ref *refs, int64_t cnt, int pass, const double *k, const Box *cb) {
    pthread_t tid[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    for (int t = 0; t < threads; t++) {
        sl[t].B = B;
        sl[t].refs = refs;
        sl[t].cnt = cnt;
        sl[t].pass = pass;
        sl[t].k = k;
        sl[t].cb = cb;
        sl[t].lo = cnt * t / threads;
        sl[t].hi = cnt * (t + 1) / threads;
    }
    for (int t = 1; t < threads; t++) started[t] = pthread_create(&tid[t], NULL, slice_main, &sl[t]) == 0;
    slice_main(&sl[0]);
    for (int t = 1; t < threads; t++) {
        if (started[t]) pthread_join(tid[t], NULL);
        else slice_main(&sl[t]); /* no thread: do it here */
    }
}

typedef struct {
    Task *v;
    int64_t n, cap;
} TaskList;

static int tasks_push(TaskList *l, Task t) {
    if (l->n == l->cap) {
        int64_t cap = l->cap ? l->cap * 2 : 64;
        Task *p = (Task *)realloc(l->v, (size_t)cap * sizeof(Task));
        if (!p) return -1;
        l->v = p;
        l->cap = cap;
    }
    l->v[l->n++] = t;
    return 0;
}

/* The split by kind: best_axis of a node split into its triangles and its parallelograms.
 * It is taken only where it beats the best centroid split by KIND_MARGIN: walls far from the
 * mesh (a statue in a room) win by far more; where they lie on it (the floor under a
 * heightfield, one box near enough) both cost about the same and the centroid split leaves
 * the mesh more of the root's slots (the gold terrain 100k: 1.6-1.8 % fewer node tests for
 * its camera and mirror rays, -2.5 % render time with the split by kind). */
#ifndef KIND_MARGIN
#define KIND_MARGIN 0.9
#endif
#define KIND_AXIS 3

/* Partition refs[0..cnt) into the triangles, then the parallelograms; returns where those start. */
static int64_t partition_by_kind(Ref *refs, int64_t cnt) {
    int64_t i = 0, j = cnt - 1;
    while (i <= j) {
        if (refs[i].prim >= 0) i++;
        else { Ref tmp = refs[i]; refs[i] = refs[j]; refs[j] = tmp; j--; }
    }
    return i;
}

/* Build the BVH2 subtree of task `first` into B->nodes (its node already exists).
 * With `deferred`, subtrees of at most `grain` refs are not built but listed there;
 * nodes of at least PAR_BIN_MIN refs bin over `threads` slices (`sl`). */
static int build_nodes(Builder *B, Task first, TaskList *deferred, int64_t grain, int threads, Slice *sl) {
    Task stack[256];
    int sp = 0;
    stack[sp++] = first;
    Box bin_box[3][MAX_BINS];
    int64_t bin_cnt[3][MAX_BINS];
    double right_area[MAX_BINS];
    int64_t right_cnt[MAX_BINS];
    const int nb = B->bins;

    while (sp > 0) {
        Task t = stack[--sp];
        int64_t cnt = t.end - t.start;
        if (deferred && cnt <= grain) {
            if (tasks_push(deferred, t) < 0) return -1;
            continue;
        }
        const int par = threads > 1 && cnt >= PAR_BIN_MIN;
        Ref *refs = B->refs + t.start;
        Box bb, cb;
        box_empty(&bb);
        box_empty(&cb);
        int64_t npar = 0;
        if (par) {
            run_slices(sl, threads, B, refs, cnt, 0, NULL, NULL);
            for (int s = 0; s < threads; s++) {
                box_grow(&bb, &sl[s].bb);
                box_grow(&cb, &sl[s].cbo);
                npar += sl[s].npar;
            }
        } else {
            for (int64_t i = 0; i < cnt; i++) {
                npar += refs[i].prim < 0;
                box_grow_ref(&bb, &refs[i]);
                for (int a = 0; a < 3; a++) {
                    float c = refs[i].lo[a] + refs[i].hi[a];
                    if (c < cb.lo[a]) cb.lo[a] = c;
                    if (c > cb.hi[a]) cb.hi[a] = c;
                }
            }
        }
        Node2 *node = &B->nodes[t.node];
        node->box = bb;
        node->npar = (int32_t)npar;
        if (t.depth > B->depth_seen) B->depth_seen = t.depth;

        int make_leaf = 0;
        int64_t mid = -1;
        const int64_t lmax = B->max_leaf;
        const int mixed = is_mixed(cnt, npar);
        if (cnt <= 1) make_leaf = 1;
        else {
            /* depth budget: a balanced (median) split from here must still fit (and a
             * split by kind under the last leaf-sized node) */
            int need = ceil_log2((cnt + lmax - 1) / lmax) + mixed;
            int forced = (t.depth + need >= B->max_depth);
            if (forced && cnt <= lmax) make_leaf = 1;
            double leafc = leaf_cost2(B, cnt, npar);
            double best = INFINITY;
            int best_axis = -1, best_split = -1;
            double k[3];
            if (!forced && !make_leaf) {
                for (int a = 0; a < 3; a++) {
                    double ext = (double)cb.hi[a] - cb.lo[a];
                    k[a] = ext > 0 ? (double)nb * (1.0 - 1e-6) / ext : 0.0;
                    for (int b = 0; b < nb; b++) { box_empty(&bin_box[a][b]); bin_cnt[a][b] = 0; }
                }
                if (par) {
                    run_slices(sl, threads, B, refs, cnt, 1, k, &cb);
                    for (int s = 0; s < threads; s++)
                        for (int a = 0; a < 3; a++)
                            for (int b = 0; b < nb; b++) {
                                box_grow(&bin_box[a][b], &sl[s].bin_box[a][b]);
                                bin_cnt[a][b] += sl[s].bin_cnt[a][b];
                            }
                } else {
                    for (int64_t i = 0; i < cnt; i++) {
                        const Ref *r = &refs[i];
                        for (int a = 0; a < 3; a++) {
                            int b = (int)(((double)(r->lo[a] + r->hi[a]) - cb.lo[a]) * k[a]);
                            if (b < 0) b = 0;
                            if (b >= nb) b = nb - 1;
                            bin_cnt[a][b]++;
                            box_grow_ref(&bin_box[a][b], r);
                        }
                    }
                }
                for (int a = 0; a < 3; a++) {
                    if (k[a] == 0.0) continue;
                    Box acc;
                    box_empty(&acc);
                    int64_t c = 0;
                    for (int b = nb - 1; b > 0; b--) {
                        box_grow(&acc, &bin_box[a][b]);
                        c += bin_cnt[a][b];
                        right_area[b] = box_area(&acc);
                        right_cnt[b] = c;
                    }
                    box_empty(&acc);
                    c = 0;
                    for (int b = 1; b < nb; b++) {
                        box_grow(&acc, &bin_box[a][b - 1]);
                        c += bin_cnt[a][b - 1];
                        if (c == 0 || right_cnt[b] == 0) continue;
                        double cost = box_area(&acc) * leaf_cost(B, c) + right_area[b] * leaf_cost(B, right_cnt[b]);
                        if (cost < best) { best = cost; best_axis = a; best_split = b; }
                    }
                }
                if (mixed) {
                    /* The split by kind as a candidate too: the parallelograms (a room's walls,
                     * big and flat, their centroids at the room's sides) apart from the
                     * triangles (a mesh inside the room). No centroid bin separates them, so
                     * without it the top nodes mix walls with parts of the mesh, and their
                     * room-sized boxes are entered by every ray (statue 100k in the box:
                     * 4.5 node tests per diffuse bounce, bench/rays.py --scene --count). */
                    Box tb, pb;
                    box_empty(&tb);
                    box_empty(&pb);
                    for (int64_t i = 0; i < cnt; i++) box_grow_ref(refs[i].prim < 0 ? &pb : &tb, &refs[i]);
                    double cost = box_area(&tb) * leaf_cost(B, cnt - npar) + box_area(&pb) * par_leaf_cost(B, npar);
                    if (cost < KIND_MARGIN * best) { best = cost; best_axis = KIND_AXIS; best_split = -1; }
                }
                double area = box_area(&bb);
                double split_cost = area > 0 ? 1.0 + best / area : INFINITY;
                if (best_axis < 0) {
                    /* all centroids in one bin (or coincide): split by count if too big */
                    if (cnt <= lmax) make_leaf = 1;
                    else forced = 1;
                } else if (cnt <= lmax && leafc <= split_cost) {
                    make_leaf = 1;
                } else if (best_axis == KIND_AXIS) {
                    mid = partition_by_kind(refs, cnt);
                    B->kind_splits++;
                } else {
                    /* partition refs by bin of the chosen axis */
                    int a = best_axis;
                    int64_t i = 0, j = cnt - 1;
                    while (i <= j) {
                        int b = (int)(((double)(refs[i].lo[a] + refs[i].hi[a]) - cb.lo[a]) * k[a]);
                        if (b < 0) b = 0;
                        if (b >= nb) b = nb - 1;
                        if (b < best_split) i++;
                        else { Ref tmp = refs[i]; refs[i] = refs[j]; refs[j] = tmp; j--; }
                    }
                    mid = i;
                    if (mid <= 0 || mid >= cnt) forced = 1;  /* cannot happen, but stay safe */
                }
            }
            if (!make_leaf && forced) {
                int axis = 0;
                double ext = -1;
                for (int a = 0; a < 3; a++) {
                    double e = (double)cb.hi[a] - cb.lo[a];
                    if (e > ext) { ext = e; axis = a; }
                }
                mid = cnt / 2;
                select_median(refs, cnt, mid, axis);
                B->forced_median++;
            }
        }
        if (make_leaf && mixed) {
            /* one kind per leaf: the triangles, then the parallelograms */
            mid = partition_by_kind(refs, cnt);
            make_leaf = 0;
            B->kind_splits++;
        }
        if (make_leaf) {
            node->left = node->right = -1;
            node->start = (int32_t)t.start;
            node->count = (int32_t)cnt;
            continue;
        }
        int64_t l = new_node(B), r = new_node(B);
        if (l < 0 || r < 0) return -1;
        node = &B->nodes[t.node]; /* realloc may have moved it */
        node->left = (int32_t)l;
        node->right = (int32_t)r;
        node->start = (int32_t)t.start;
        node->count = (int32_t)cnt;
        if (sp + 2 > 256) return -1; /* depth is capped well below this */
        stack[sp++] = (Task){r, t.start + mid, t.end, t.depth + 1};
        stack[sp++] = (Task){l, t.start, t.start + mid, t.depth + 1};
    }
    return 0;
}

/* One thread of the subtree phase: takes the next deferred task until none is left,
 * building each into its own Builder's node array (local node 0: the task's root). */
typedef struct {
    Builder local;
    const TaskList *tasks;
    int64_t *next;            /* shared: the next task to take */
    pthread_mutex_t *lock;
    int64_t *first_node;      /* per task: its first node in `local`, then its count */
    int64_t *node_count;
    int *owner;               /* per task: the thread that built it */
    int id;
    int rc;
} SubtreeWorker;

static void *subtree_main(void *arg) {
    SubtreeWorker *w = (SubtreeWorker *)arg;
    for (;;) {
        pthread_mutex_lock(w->lock);
        int64_t k = (*w->next)++;
        pthread_mutex_unlock(w->lock);
        if (k >= w->tasks->n || w->rc) break;
        Task t = w->tasks->v[k];
        int64_t root = new_node(&w->local);
        if (root < 0) { w->rc = -1; break; }
        w->first_node[k] = root;
        w->owner[k] = w->id;
        t.node = root;
        if (build_nodes(&w->local, t, NULL, 0, 1, NULL) < 0) { w->rc = -1; break; }
        w->node_count[k] = w->local.nnodes - root;
    }
    return NULL;
}

/* Build the BVH2 over B->refs[0..n) on `threads` threads. Returns 0 or -1 (out of memory). */
static int build_bvh2(Builder *B, int64_t n, int threads) {
    int64_t root = new_node(B);
    if (root < 0) return -1;
    Task first = {root, 0, n, 0};
    if (threads <= 1 || n < 2 * PAR_BIN_MIN) return build_nodes(B, first, NULL, 0, 1, NULL);
    Slice *sl = (Slice *)malloc((size_t)threads * sizeof(Slice));
    TaskList tasks = {0};
    if (!sl) return -1;
    /* subtrees small enough that a few dozen per thread balance the load */
    int64_t grain = n / (16 * threads);
    int rc = build_nodes(B, first, &tasks, grain, threads, sl);
    free(sl);
    if (rc < 0 || tasks.n == 0) { free(tasks.v); return rc; }

    int64_t *first_node = (int64_t *)calloc((size_t)tasks.n, sizeof(int64_t));
    int64_t *node_count = (int64_t *)calloc((size_t)tasks.n, sizeof(int64_t));
    int *owner = (int *)calloc((size_t)tasks.n, sizeof(int));
    SubtreeWorker *w = (SubtreeWorker *)calloc((size_t)threads, sizeof(SubtreeWorker));
    pthread_t tid[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    pthread_mutex_t lock;
    int64_t next = 0;
    if (!first_node || !node_count || !owner || !w) rc = -1;
    if (rc == 0) {
        pthread_mutex_init(&lock, NULL);
        for (int i = 0; i < threads; i++) {
            w[i].local = *B;
            w[i].local.nodes = NULL;
            w[i].local.nnodes = w[i].local.cap = 0;
            w[i].local.depth_seen = 0;
            w[i].local.forced_median = w[i].local.kind_splits = 0;
            w[i].tasks = &tasks;
            w[i].next = &next;
            w[i].lock = &lock;
            w[i].first_node = first_node;
            w[i].node_count = node_count;
            w[i].owner = owner;
            w[i].id = i;
        }
        for (int i = 1; i < threads; i++) started[i] = pthread_create(&tid[i], NULL, subtree_main, &w[i]) == 0;
        subtree_main(&w[0]);
        for (int i = 1; i < threads; i++)
            if (started[i]) pthread_join(tid[i], NULL);
        pthread_mutex_destroy(&lock);
        for (int i = 0; i < threads; i++) {
            if (w[i].rc) rc = -1;
            if (w[i].local.depth_seen > B->depth_seen) B->depth_seen = w[i].local.depth_seen;
            B->forced_median += w[i].local.forced_median;
            B->kind_splits += w[i].local.kind_splits;
        }
        if (next < tasks.n) rc = -1; /* a thread stopped early: out of memory */
    }
    /* append each task's nodes in task order: local index root + j (j >= 1) -> base + j - 1 */
    for (int64_t k = 0; rc == 0 && k < tasks.n; k++) {
        const Node2 *src = w[owner[k]].local.nodes + first_node[k];
        const int64_t m = node_count[k], base = B->nnodes, shift = base - 1 - first_node[k];
        for (int64_t j = 1; j < m && rc == 0; j++)
            if (new_node(B) < 0) rc = -1;
        if (rc) break;
        Node2 *dst = B->nodes;
        for (int64_t j = 0; j < m; j++) {
            Node2 x = src[j];
            if (!IS_LEAF2(&x)) { x.left = (int32_t)(x.left + shift); x.right = (int32_t)(x.right + shift); }
            if (j == 0) dst[tasks.v[k].node] = x;
            else dst[base + j - 1] = x;
        }
    }
    if (w)
        for (int i = 0; i < threads; i++) free(w[i].local.nodes);
    free(w);
    free(owner);
    free(node_count);
    free(first_node);
    free(tasks.v);
    return rc;
}

/* ---- growable float32 output ------------------------------------------------ */
typedef struct {
    float *p;
    int64_t n, cap;
} FBuf;

static float *fbuf_grow(FBuf *f, int64_t k) {
    if (f->n + k > f->cap) {
        int64_t cap = f->cap ? f->cap : 4096;
        while (cap < f->n + k) cap *= 2;
        float *q = (float *)realloc(f->p, (size_t)cap * sizeof(float));
        if (!q) return NULL;
        f->p = q;
        f->cap = cap;
    }
    float *r = f->p + f->n;
    f->n += k;
    return r;
}

typedef struct {
    const float *tris;    /* n*9 */
    const float *sph;     /* m*4 */
    const float *sph_box; /* m*6 (lo, hi) or NULL: the boxes of the sphere tree's primitives */
    const int32_t *pairs; /* k*2: the triangles of each parallelogram */
    const int32_t *prim_of; /* triangle tree refs: the unpaired triangles, then ~q per pair q (NULL: no pairs) */
    int kind;             /* the tree: 0 triangles and parallelograms, 1 spheres */
    Builder *B;
    FBuf *nodes, *prims;
    int64_t wide_nodes, leaves, packets, max_wide_depth, filled_lanes;
    int error;
} Collapse;


/* Write lane l of packet pk (row stride W) for the primitive ref.prim of kind C->kind. */
static void write_lane(const Collapse *C, float *pk, int W, int l, int32_t prim) {
    if (C->kind == 1) {
        lane_sphere(pk, W, l, C->sph + (int64_t)prim * 4);
        pk[SPH_ID_ROW * W + l] = as_f32(prim);
    } else if (prim >= 0) {
        lane_triangle(pk, W, l, C->tris + (int64_t)prim * 9);
        pk[TRI_ID_ROW * W + l] = as_f32(prim);
    } else {
        const int64_t q = ~(int64_t)prim;
        const int32_t ia = C->pairs[2 * q], ib = C->pairs[2 * q + 1];
        const float *a = C->tris + (int64_t)ia * 9, *b = C->tris + (int64_t)ib * 9;
        lane_parallelogram(pk, W, l, a, b);
        pk[PAR_IDA_ROW * W + l] = as_f32(ia);
        pk[PAR_IDB_ROW * W + l] = as_f32(ib);
    }
}

/* Emit the packets of one BVH2 leaf (one kind); returns its (negative) leaf reference. */
static int32_t emit_leaf(Collapse *C, const Node2 *leaf) {
    const int W = C->B->width;
    const int kind = C->kind == 1 ? KIND_SPH : (leaf->npar > 0 ? KIND_PAR : KIND_TRI);
    if (is_mixed(leaf->count, leaf->npar)) { C->error = 2; return EMPTY_REF; }
    const int rows = kind == KIND_TRI ? TRI_ROWS : (kind == KIND_PAR ? PAR_ROWS : SPH_ROWS);
    int64_t npk = (leaf->count + W - 1) / W;
    if (npk > LEAF_MAX_PACKETS) { C->error = 2; return EMPTY_REF; }
    if (C->prims->n % (2 * W)) { C->error = 3; return EMPTY_REF; }
    int64_t unit = C->prims->n / (2 * W);
    if ((uint64_t)unit > LEAF_OFFSET_MAX) { C->error = 4; return EMPTY_REF; }
    float *out = fbuf_grow(C->prims, npk * rows * W);
    if (!out) { C->error = 1; return EMPTY_REF; }
    for (int64_t p = 0; p < npk; p++) {
        float *pk = out + p * rows * W;
        for (int l = 0; l < W; l++) {
            int64_t i = p * W + l;
            if (i >= leaf->count) i = leaf->count - 1; /* pad with a duplicate: same hit, same id */
            else C->filled_lanes++;
            write_lane(C, pk, W, l, C->B->refs[leaf->start + i].prim);
        }
    }
    C->leaves++;
    C->packets += npk;
    uint32_t code = ((uint32_t)kind << LEAF_KIND_SHIFT) | ((uint32_t)(npk - 1) << LEAF_PACKETS_SHIFT) | (uint32_t)unit;
    return ~(int32_t)code;
}

/* ---- optimal collapse to 8-wide nodes (Ylitie, Karras, Laine 2017, sec. 3.1) -------
 * cost[n][j]: least SAH cost of the BVH2 subtree n when it may occupy up to j child
 * slots of its wide parent (j = 1: n is one child: a leaf or a wide node of its own).
 *   leaf(n)     = A(n) packet_cost ceil(P(n) / W)           (if P(n) <= max_leaf and of one kind)
 *   internal(n) = A(n) + min_i cost[l][i] + cost[r][8 - i]   (n as a wide node)
 *   cost[n][1]  = min(leaf, internal);  cost[n][j] = min(cost[n][j-1], min_i cost[l][i] + cost[r][j - i])
 * Small subtrees thus merge into leaves and sparse bottom nodes fold into their parents. */
typedef struct {
    double cost[WIDE + 1];
    int8_t split[WIDE + 1]; /* j >= 2: slots given to the left child, 0: use j - 1 slots; j = 1: 1 leaf, 0 node */
} Dp;

static void dp_compute(const Builder *B, const Node2 *N, int64_t nn, Dp *dp) {
    for (int64_t n = nn - 1; n >= 0; n--) { /* children have larger indices than parents */
        const Node2 *x = &N[n];
        Dp *d = &dp[n];
        double area = box_area(&x->box);
        double leaf = x->count <= B->max_leaf && !is_mixed(x->count, x->npar) ? area * leaf_cost2(B, x->count, x->npar) : INFINITY;
        if (IS_LEAF2(x)) {
            for (int j = 1; j <= WIDE; j++) { d->cost[j] = leaf; d->split[j] = 0; }
            d->split[1] = 1;
            continue;
        }
        const Dp *l = &dp[x->left], *r = &dp[x->right];
        double dist[WIDE + 1];
        int8_t arg[WIDE + 1];
        for (int j = 2; j <= WIDE; j++) {
            dist[j] = INFINITY;
            arg[j] = 1;
            for (int i = 1; i < j; i++) {
                double c = l->cost[i] + r->cost[j - i];
                if (c < dist[j]) { dist[j] = c; arg[j] = (int8_t)i; }
            }
        }
        double internal = area + dist[WIDE];
        d->cost[1] = leaf <= internal ? leaf : internal;
        d->split[1] = leaf <= internal ? 1 : 0;
        for (int j = 2; j <= WIDE; j++) {
            if (d->cost[j - 1] <= dist[j]) { d->cost[j] = d->cost[j - 1]; d->split[j] = 0; }
            else { d->cost[j] = dist[j]; d->split[j] = arg[j]; }
        }
    }
}

/* The BVH2 nodes that become the children of n's wide node when n may use k slots. */
static void dp_gather(const Node2 *N, const Dp *dp, int32_t n, int k, int32_t *out, int *nout) {
    while (k > 1 && dp[n].split[k] == 0) k--;
    if (k == 1) { out[(*nout)++] = n; return; }
    int i = dp[n].split[k];
    dp_gather(N, dp, N[n].left, i, out, nout);
    dp_gather(N, dp, N[n].right, k - i, out, nout);
}

static inline int dp_is_leaf(const Node2 *N, const Dp *dp, int32_t n) {
    return IS_LEAF2(&N[n]) || dp[n].split[1] == 1;
}

/* Write one wide node: SoA float rows of the child boxes, then the child refs. */
static void write_node(float *nd, const Box *boxes, const int32_t *refs, int nc) {
    static const int lo_row[3] = {BVH_NODE_LO_X, BVH_NODE_LO_Y, BVH_NODE_LO_Z};
    static const int hi_row[3] = {BVH_NODE_HI_X, BVH_NODE_HI_Y, BVH_NODE_HI_Z};
    for (int i = 0; i < WIDE; i++) {
        for (int a = 0; a < 3; a++) {
            nd[lo_row[a] + i] = i < nc ? boxes[i].lo[a] : 1.0f; /* empty: inverted, and masked by its ref */
            nd[hi_row[a] + i] = i < nc ? boxes[i].hi[a] : -1.0f;
        }
        nd[BVH_NODE_CHILD + i] = as_f32(refs[i]);
        nd[BVH_NODE_PAD + i] = 0.0f;
    }
}

/* Write the wide node of the BVH2 subtree n2 (decided internal); returns its index. */
static int32_t collapse(Collapse *C, const Dp *dp, int32_t n2, int depth) {
    const Node2 *N = C->B->nodes;
    int32_t ch[WIDE];
    int nc = 0;
    int li = 1; /* the split of the 8 slots that internal(n2) chose */
    double best = INFINITY;
    for (int i = 1; i < WIDE; i++) {
        double c = dp[N[n2].left].cost[i] + dp[N[n2].right].cost[WIDE - i];
        if (c < best) { best = c; li = i; }
    }
    dp_gather(N, dp, N[n2].left, li, ch, &nc);
    dp_gather(N, dp, N[n2].right, WIDE - li, ch, &nc);
    if (depth + 1 > C->max_wide_depth) C->max_wide_depth = depth + 1;
    int64_t idx = C->nodes->n / NODE_FLOATS;
    if (idx >= (1 << 30)) { C->error = 4; return 0; }
    if (!fbuf_grow(C->nodes, NODE_FLOATS)) { C->error = 1; return 0; }
    C->wide_nodes++;
    int32_t refs[WIDE];
    Box boxes[WIDE];
    for (int i = 0; i < WIDE; i++) refs[i] = EMPTY_REF;
    for (int i = 0; i < nc && !C->error; i++) {
        refs[i] = dp_is_leaf(N, dp, ch[i]) ? emit_leaf(C, &N[ch[i]]) : collapse(C, dp, ch[i], depth + 1);
        boxes[i] = N[ch[i]].box;
    }
    if (C->error) return 0;
    write_node(C->nodes->p + idx * NODE_FLOATS, boxes, refs, nc); /* after recursion: the buffer may have moved */
    return (int32_t)idx;
}

/* Build one tree (triangles or spheres) and append it; returns its root ref and box. */
static int build_tree(Collapse *C, int64_t n, int32_t *root_ref, Box *root_box, int64_t *bvh2_nodes, int threads) {
    Builder *B = C->B;
    B->refs = (Ref *)malloc((size_t)n * sizeof(Ref));
    if (!B->refs) return -1;
    for (int64_t i = 0; i < n; i++) {
        Ref *r = &B->refs[i];
        r->prim = (int32_t)i;
        if (C->kind == 0 && C->prim_of) {
            r->prim = C->prim_of[i];
        }
        if (C->kind == 0 && r->prim < 0) {
            const int64_t q = ~(int64_t)r->prim;
            const float *a = C->tris + (int64_t)C->pairs[2 * q] * 9, *b = C->tris + (int64_t)C->pairs[2 * q + 1] * 9;
            for (int k = 0; k < 3; k++) {  /* the four corners p0 p1 p2 (triangle a) and p3 */
                float lo = a[k], hi = a[k];
                for (int c = 1; c < 4; c++) {
                    float x = c < 3 ? a[3 * c + k] : b[6 + k];
                    if (x < lo) lo = x;
                    if (x > hi) hi = x;
                }
                r->lo[k] = lo;
                r->hi[k] = hi;
            }
        } else if (C->kind == 0) {
            const float *v = C->tris + (int64_t)r->prim * 9;
            for (int a = 0; a < 3; a++) {
                float lo = v[a], hi = v[a];
                if (v[3 + a] < lo) lo = v[3 + a];
                if (v[3 + a] > hi) hi = v[3 + a];
                if (v[6 + a] < lo) lo = v[6 + a];
                if (v[6 + a] > hi) hi = v[6 + a];
                r->lo[a] = lo;
                r->hi[a] = hi;
            }
        } else {
            const float *s = C->sph + i * 4;
            float rad = fabsf(s[3]);
            if (C->sph_box) {  /* given (an ellipsoid's exact box), already rounded outward */
                for (int a = 0; a < 3; a++) {
                    r->lo[a] = C->sph_box[i * 6 + a];
                    r->hi[a] = C->sph_box[i * 6 + 3 + a];
                }
            } else
            for (int a = 0; a < 3; a++) {
                /* round outward: the box must contain the float sphere */
                r->lo[a] = nextafterf(s[a] - rad, -INFINITY);
                r->hi[a] = nextafterf(s[a] + rad, INFINITY);
            }
        }
    }
    B->nnodes = 0;
    B->depth_seen = 0;
    const int max_leaf = B->max_leaf;
    if (n <= B->small_tree && n > B->max_leaf) B->max_leaf = (int)n;
    B->par_each = n > B->small_tree;
    int rc = build_bvh2(B, n, threads);
    if (rc < 0) { B->max_leaf = max_leaf; return -1; }
    *bvh2_nodes += B->nnodes;
    *root_box = B->nodes[0].box;
    Dp *dp = (Dp *)malloc((size_t)B->nnodes * sizeof(Dp));
    if (!dp) { B->max_leaf = max_leaf; return -1; }
    dp_compute(B, B->nodes, B->nnodes, dp);
    B->max_leaf = max_leaf;
    if (dp_is_leaf(B->nodes, dp, 0)) *root_ref = emit_leaf(C, &B->nodes[0]);
    else *root_ref = collapse(C, dp, 0, 0);
    free(dp);
    free(B->refs);
    B->refs = NULL;
    return C->error ? -1 : 0;
}

static int get_int_buffer(PyObject *obj, Py_buffer *view, const char *what) {
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (view->itemsize != 4 || (view->format && strcmp(view->format, "i") != 0 && strcmp(view->format, "<i") != 0 && strcmp(view->format, "=i") != 0 && strcmp(view->format, "l") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous int32 buffer", what);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *py_build(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"triangles", "spheres", "packet_width", "max_leaf", "bins", "max_depth", "packet_cost",
                             "pairs", "small_tree", "threads", "sphere_boxes", NULL};
    PyObject *tri_obj, *sph_obj, *pair_obj = Py_None, *box_obj = Py_None;
    int width = 8, max_leaf = 8, bins = 16, max_depth = 38, small_tree = 0, threads = 1;
    double packet_cost = 1.0;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OO|iiiidOiiO", kwlist, &tri_obj, &sph_obj, &width, &max_leaf, &bins,
                                     &max_depth, &packet_cost, &pair_obj, &small_tree, &threads, &box_obj))
        return NULL;
    if (small_tree < 0 || small_tree > 8 * width) return PyErr_Format(PyExc_ValueError, "small_tree must be in 0..%d", 8 * width);
    if (!(packet_cost > 0.0 && packet_cost < 100.0)) return PyErr_Format(PyExc_ValueError, "packet_cost must be in (0, 100)");
    if (threads < 1 || threads > MAX_THREADS) return PyErr_Format(PyExc_ValueError, "threads must be in 1..%d", MAX_THREADS);
    if (width != 4 && width != 8) return PyErr_Format(PyExc_ValueError, "packet_width must be 4 or 8");
    if (max_leaf < 1 || max_leaf > 8 * width) return PyErr_Format(PyExc_ValueError, "max_leaf must be in 1..%d", 8 * width);
    if (bins < 2 || bins > MAX_BINS) return PyErr_Format(PyExc_ValueError, "bins must be in 2..%d", MAX_BINS);
    if (max_depth < 4 || max_depth > 200) return PyErr_Format(PyExc_ValueError, "max_depth must be in 4..200");

    Py_buffer tv, sv;
    if (get_float_buffer(tri_obj, &tv, "triangles", 0) < 0) return NULL;
    if (get_float_buffer(sph_obj, &sv, "spheres", 0) < 0) { PyBuffer_Release(&tv); return NULL; }
    int64_t nt = (int64_t)(tv.len / 4) / 9, ns = (int64_t)(sv.len / 4) / 4;
    if (nt * 9 * 4 != tv.len || ns * 4 * 4 != sv.len || nt > INT32_MAX / 2 || ns > INT32_MAX / 2) {
        PyBuffer_Release(&tv);
        PyBuffer_Release(&sv);
        return PyErr_Format(PyExc_ValueError, "triangles must hold n*9 and spheres m*4 float32 values");
    }
    Py_buffer bv = {0};
    int have_boxes = 0;
    if (box_obj != Py_None) {
        if (get_float_buffer(box_obj, &bv, "sphere_boxes", 0) < 0) { PyBuffer_Release(&tv); PyBuffer_Release(&sv); return NULL; }
        have_boxes = 1;
        if (bv.len != ns * 6 * 4) {
            PyBuffer_Release(&tv);
            PyBuffer_Release(&sv);
            PyBuffer_Release(&bv);
            return PyErr_Format(PyExc_ValueError, "sphere_boxes must hold m*6 float32 values");
        }
    }
    /* parallelograms: the triangle tree gets the unpaired triangles, then one ref per pair */
    Py_buffer pv = {0};
    int have_pairs = 0;
    int64_t np_ = 0, nrefs = nt;
    int32_t *prim_of = NULL;
    if (pair_obj != Py_None) {
        if (get_int_buffer(pair_obj, &pv, "pairs") < 0) { PyBuffer_Release(&tv); PyBuffer_Release(&sv); return NULL; }
        have_pairs = 1;
        np_ = (int64_t)(pv.len / 4) / 2;
        const char *err = NULL;
        if (np_ * 2 * 4 != pv.len) err = "pairs must hold k*2 int32 values";
        uint8_t *used = err || np_ == 0 ? NULL : (uint8_t *)calloc((size_t)nt, 1);
        if (!err && np_ > 0 && !used) err = "out of memory";
        const int32_t *pr = (const int32_t *)pv.buf;
        for (int64_t i = 0; !err && i < 2 * np_; i++) {
            if (pr[i] < 0 || pr[i] >= nt) err = "pairs index a triangle out of range";
            else if (used[pr[i]]) err = "a triangle is in two pairs";
            else used[pr[i]] = 1;
        }
        if (!err && np_ > 0) {
            nrefs = nt - np_;
            prim_of = (int32_t *)malloc((size_t)(nrefs > 0 ? nrefs : 1) * sizeof(int32_t));
            if (!prim_of) err = "out of memory";
            else {
                int64_t k = 0;
                for (int64_t i = 0; i < nt; i++)
                    if (!used[i]) prim_of[k++] = (int32_t)i;
                for (int64_t q = 0; q < np_; q++) prim_of[k++] = ~(int32_t)q;
            }
        }
        free(used);
        if (err) {
            free(prim_of);
            PyBuffer_Release(&tv);
            PyBuffer_Release(&sv);
            PyBuffer_Release(&pv);
            if (have_boxes) PyBuffer_Release(&bv);
            return PyErr_Format(PyExc_ValueError, "%s", err);
        }
    }

    Builder B = {0};
    B.width = width;
    B.max_leaf = max_leaf;
    B.small_tree = small_tree;
    B.bins = bins;
    B.max_depth = max_depth;
    B.packet_cost = packet_cost;
    FBuf nodes = {0}, prims = {0};
    Collapse C = {0};
    C.tris = (const float *)tv.buf;
    C.sph = (const float *)sv.buf;
    C.sph_box = have_boxes ? (const float *)bv.buf : NULL;
    C.pairs = have_pairs ? (const int32_t *)pv.buf : NULL;
    C.prim_of = prim_of;
    C.B = &B;
    C.nodes = &nodes;
    C.prims = &prims;
    int32_t roots[2] = {EMPTY_REF, EMPTY_REF};
    Box boxes[2];
    int64_t bvh2_nodes = 0;
    int rc = 0;
    int depth_tri = 0, depth_sph = 0;

    Py_BEGIN_ALLOW_THREADS
    /* reserve the root slot first when both kinds exist, so the root is node 0 */
    int both = nrefs > 0 && ns > 0;
    if (both) {
        if (!fbuf_grow(&nodes, NODE_FLOATS)) rc = -1;
        else C.wide_nodes++;
    }
    if (rc == 0 && nrefs > 0) {
        C.kind = 0;
        rc = build_tree(&C, nrefs, &roots[0], &boxes[0], &bvh2_nodes, threads);
        depth_tri = B.depth_seen;
    }
    if (rc == 0 && ns > 0) {
        C.kind = 1;
        rc = build_tree(&C, ns, &roots[1], &boxes[1], &bvh2_nodes, threads);
        depth_sph = B.depth_seen;
    }
    if (rc == 0 && both) {
        int32_t refs[WIDE];
        for (int i = 0; i < WIDE; i++) refs[i] = i < 2 ? roots[i] : EMPTY_REF;
        write_node(nodes.p, boxes, refs, 2);
        C.max_wide_depth += 1;
    }
    Py_END_ALLOW_THREADS

    free(B.nodes);
    free(B.refs);
    free(prim_of);
    PyBuffer_Release(&tv);
    PyBuffer_Release(&sv);
    if (have_pairs) PyBuffer_Release(&pv);
    if (have_boxes) PyBuffer_Release(&bv);
    if (rc != 0) {
        free(nodes.p);
        free(prims.p);
        if (C.error == 2) return PyErr_Format(PyExc_RuntimeError, "internal: leaf larger than 8 packets");
        if (C.error == 4) return PyErr_Format(PyExc_ValueError, "scene too large for the BVH leaf encoding");
        return PyErr_NoMemory();
    }
    int32_t root = EMPTY_REF;
    if (nrefs > 0 && ns > 0) root = 0;
    else if (nrefs > 0) root = roots[0];
    else if (ns > 0) root = roots[1];

    PyObject *nb = PyByteArray_FromStringAndSize(nodes.p ? (const char *)nodes.p : "", (Py_ssize_t)(nodes.n * 4));
    PyObject *pb = PyByteArray_FromStringAndSize(prims.p ? (const char *)prims.p : "", (Py_ssize_t)(prims.n * 4));
    free(nodes.p);
    free(prims.p);
    if (!nb || !pb) { Py_XDECREF(nb); Py_XDECREF(pb); return NULL; }
    PyObject *res = Py_BuildValue(
        "{s:N,s:N,s:i,s:L,s:L,s:L,s:L,s:L,s:i,s:i,s:L,s:L,s:i,s:L,s:L}",
        "nodes", nb, "prims", pb, "root", (int)root,
        "wide_nodes", (long long)C.wide_nodes, "leaves", (long long)C.leaves,
        "packets", (long long)C.packets, "bvh2_nodes", (long long)bvh2_nodes,
        "max_wide_depth", (long long)C.max_wide_depth,
        "bvh2_depth_triangles", depth_tri, "bvh2_depth_spheres", depth_sph,
        "forced_median_splits", (long long)B.forced_median,
        "filled_lanes", (long long)C.filled_lanes, "packet_width", width,
        "parallelograms", (long long)np_, "kind_splits", (long long)B.kind_splits);
    return res;
}

static PyMethodDef methods[] = {
    {"build", (PyCFunction)(void (*)(void))py_build, METH_VARARGS | METH_KEYWORDS,
     "build(triangles, spheres, packet_width=8, max_leaf=8, bins=16, max_depth=38, packet_cost=1.0, pairs=None, small_tree=0, threads=1, sphere_boxes=None) -> dict"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_build", "Binned-SAH BVH builder (C).", -1, methods};

PyMODINIT_FUNC PyInit__build(void) {
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    PyModule_AddIntConstant(m, "WIDE", WIDE);
    PyModule_AddIntConstant(m, "NODE_FLOATS", NODE_FLOATS);
    PyModule_AddIntConstant(m, "TRI_ROWS", TRI_ROWS);
    PyModule_AddIntConstant(m, "SPH_ROWS", SPH_ROWS);
    PyModule_AddIntConstant(m, "PAR_ROWS", PAR_ROWS);
    PyModule_AddIntConstant(m, "EMPTY_REF", EMPTY_REF);
    return m;
}
