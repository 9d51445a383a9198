/* unpickle.c — the restricted pickle reader of unpickle.h: a loop over protocol 2-5 opcodes with a
 * value stack, mark stack and memo, building e3g_pyval nodes in one arena (the document). numpy
 * arrays are rebuilt from the exact opcode patterns numpy emits (_reconstruct + BUILD state,
 * _frombuffer, scalar); the few globals those patterns use are recognised by name and interpreted,
 * never imported or called. It does not support sets, class instances, persistent ids or
 * out-of-band buffers, and it bounds memory, stack depth and memo size. */
#include "unpickle.h"

#include "fsutil.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* What an E3G_PY_INTERNAL node stands for. */
enum {
    K_RECONSTRUCT = 1, /* numpy.core.multiarray._reconstruct */
    K_SCALAR,          /* numpy.core.multiarray.scalar */
    K_FROMBUFFER,      /* numpy.core.numeric._frombuffer */
    K_NDARRAY_CLASS,   /* numpy.ndarray */
    K_DTYPE_CLASS,     /* numpy.dtype */
    K_CODECS_ENCODE,   /* _codecs.encode */
    K_BYTES_CLASS,     /* __builtin__.bytes / builtins.bytes: protocol 2's b'' is bytes() */
    K_DTYPE,           /* a dtype object; its descriptor in ->dtype */
    K_UNBUILT_ARRAY,   /* made by _reconstruct, waiting for BUILD */
};

#define MAX_STACK 1000000
#define MAX_MEMO (1 << 22)

struct e3g_pickle {
    e3g_pyval **nodes;
    size_t nnodes, cap;
    size_t bytes, limit;
    e3g_pyval *root;
};

typedef struct up {
    const uint8_t *b;
    size_t n, pos, op_pos;
    const char *name;
    e3g_pickle *doc;
    e3g_pyval **stack;
    size_t sp, scap;
    size_t *marks;
    size_t nmarks, mcap;
    e3g_pyval **memo;
    size_t memo_cap, memo_len; /* memo_len: entries stored, where MEMOIZE puts the next */
    e3g_err *err;
} up;

static int fail_at(up *u, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int fail_at(up *u, const char *fmt, ...)
{
    char what[1536];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    return e3g_fail(u->err, "%.400s: byte %zu: %s", u->name, u->op_pos, what);
}

/* ---- the arena ---- */

static int charge(up *u, size_t bytes)
{
    if (bytes > u->doc->limit - u->doc->bytes)
        return fail_at(u, "pickle needs more than %zu MiB of memory for its values: refused",
                       u->doc->limit >> 20);
    u->doc->bytes += bytes;
    return 0;
}

static e3g_pyval *new_node(up *u, e3g_py_type type)
{
    if (charge(u, sizeof(e3g_pyval)) != 0)
        return NULL;
    e3g_pickle *d = u->doc;
    if (d->nnodes == d->cap) {
        d->cap = d->cap ? 2 * d->cap : 256;
        d->nodes = e3g_realloc(d->nodes, d->cap * sizeof *d->nodes);
    }
    e3g_pyval *v = e3g_calloc(1, sizeof *v);
    v->type = type;
    d->nodes[d->nnodes++] = v;
    return v;
}

static e3g_pyval *new_internal(up *u, int kind)
{
    e3g_pyval *v = new_node(u, E3G_PY_INTERNAL);
    if (v)
        v->internal = kind;
    return v;
}

void e3g_pickle_free(e3g_pickle *p)
{
    if (!p)
        return;
    for (size_t i = 0; i < p->nnodes; i++) {
        free(p->nodes[i]->s);
        free(p->nodes[i]->items);
        free(p->nodes[i]->data);
        free(p->nodes[i]);
    }
    free(p->nodes);
    free(p);
}

const e3g_pyval *e3g_pickle_root(const e3g_pickle *p)
{
    return p->root;
}

/* ---- reading the byte stream ---- */

static int need(up *u, size_t k)
{
    if (k > u->n - u->pos) {
        char what[64];
        snprintf(what, sizeof what, "%zu", k);
        return fail_at(u, "truncated: the opcode needs %s more bytes than the file has", what);
    }
    return 0;
}

static uint64_t read_le(up *u, int k)
{
    uint64_t x = 0;
    for (int i = 0; i < k; i++)
        x |= (uint64_t)u->b[u->pos + i] << (8 * i);
    u->pos += (size_t)k;
    return x;
}

/* A text argument up to '\n' (protocol 0 opcodes), into buf. */
static int read_line(up *u, char *buf, size_t cap)
{
    const uint8_t *nl = memchr(u->b + u->pos, '\n', u->n - u->pos);
    if (!nl)
        return fail_at(u, "truncated: %s", "text argument without a newline");
    size_t len = (size_t)(nl - (u->b + u->pos));
    if (len >= cap)
        return fail_at(u, "text argument longer than %zu bytes: refused", cap - 1);
    memcpy(buf, u->b + u->pos, len);
    buf[len] = '\0';
    u->pos += len + 1;
    return 0;
}

/* ---- stack, marks, memo ---- */

static int push(up *u, e3g_pyval *v)
{
    if (!v)
        return -1;
    if (u->sp == MAX_STACK)
        return fail_at(u, "stack deeper than %d items: refused", MAX_STACK);
    if (u->sp == u->scap) {
        u->scap = u->scap ? 2 * u->scap : 64;
        u->stack = e3g_realloc(u->stack, u->scap * sizeof *u->stack);
    }
    u->stack[u->sp++] = v;
    return 0;
}

static e3g_pyval *pop(up *u)
{
    size_t floor = u->nmarks ? u->marks[u->nmarks - 1] : 0;
    if (u->sp <= floor) {
        fail_at(u, "malformed pickle: %s", "stack underflow");
        return NULL;
    }
    return u->stack[--u->sp];
}

static e3g_pyval *top(up *u)
{
    size_t floor = u->nmarks ? u->marks[u->nmarks - 1] : 0;
    if (u->sp <= floor) {
        fail_at(u, "malformed pickle: %s", "stack underflow");
        return NULL;
    }
    return u->stack[u->sp - 1];
}

static int push_mark(up *u)
{
    if (u->nmarks == MAX_STACK)
        return fail_at(u, "more than %d nested marks: refused", MAX_STACK);
    if (u->nmarks == u->mcap) {
        u->mcap = u->mcap ? 2 * u->mcap : 16;
        u->marks = e3g_realloc(u->marks, u->mcap * sizeof *u->marks);
    }
    u->marks[u->nmarks++] = u->sp;
    return 0;
}

/* Removes the topmost mark; the items above it are stack[*begin .. sp). */
static int pop_mark(up *u, size_t *begin)
{
    if (u->nmarks == 0)
        return fail_at(u, "malformed pickle: %s", "no MARK on the stack");
    *begin = u->marks[--u->nmarks];
    return 0;
}

static int memo_put(up *u, uint64_t idx)
{
    if (idx >= MAX_MEMO)
        return fail_at(u, "memo index %llu beyond %d: refused", (unsigned long long)idx, MAX_MEMO);
    e3g_pyval *v = top(u);
    if (!v)
        return -1;
    if (idx >= u->memo_cap) {
        size_t cap = u->memo_cap ? u->memo_cap : 64;
        while (cap <= idx)
            cap *= 2;
        if (charge(u, (cap - u->memo_cap) * sizeof *u->memo) != 0)
            return -1;
        u->memo = e3g_realloc(u->memo, cap * sizeof *u->memo);
        memset(u->memo + u->memo_cap, 0, (cap - u->memo_cap) * sizeof *u->memo);
        u->memo_cap = cap;
    }
    u->memo_len += u->memo[idx] == NULL;
    u->memo[idx] = v;
    return 0;
}

static int memo_get(up *u, uint64_t idx)
{
    if (idx >= u->memo_cap || !u->memo[idx])
        return fail_at(u, "malformed pickle: %s", "memo lookup of an index never stored");
    return push(u, u->memo[idx]);
}

/* ---- scalars and strings ---- */

static int push_int(up *u, int64_t x, e3g_py_type type)
{
    e3g_pyval *v = new_node(u, type);
    if (v)
        v->i = x;
    return push(u, v);
}

static int push_float(up *u, double x)
{
    e3g_pyval *v = new_node(u, E3G_PY_FLOAT);
    if (v)
        v->f = x;
    return push(u, v);
}

static e3g_pyval *make_string(up *u, e3g_py_type type, const void *bytes, size_t len)
{
    if (charge(u, len + 1) != 0)
        return NULL;
    e3g_pyval *v = new_node(u, type);
    if (!v)
        return NULL;
    v->s = e3g_malloc(len + 1);
    memcpy(v->s, bytes, len);
    v->s[len] = '\0';
    v->len = len;
    return v;
}

/* STR / BYTES with a k-byte little-endian length. */
static int push_counted(up *u, int k, e3g_py_type type)
{
    if (need(u, (size_t)k) != 0)
        return -1;
    uint64_t len = read_le(u, k);
    if (need(u, len) != 0)
        return -1;
    e3g_pyval *v = make_string(u, type, u->b + u->pos, (size_t)len);
    u->pos += (size_t)len;
    return push(u, v);
}

/* LONG1 / LONG4: little-endian two's complement of len bytes; beyond 64 bits is refused. */
static int push_long(up *u, int k)
{
    if (need(u, (size_t)k) != 0)
        return -1;
    uint64_t len = read_le(u, k);
    if (len > 8)
        return fail_at(u, "integer wider than 64 bits: not supported");
    if (need(u, len) != 0)
        return -1;
    uint64_t x = read_le(u, (int)len);
    if (len > 0 && len < 8 && (x >> (8 * len - 1)) & 1)
        x |= ~(uint64_t)0 << (8 * len);
    return push_int(u, (int64_t)x, E3G_PY_INT);
}

static int push_text_number(up *u, int is_float)
{
    char buf[128], *end;
    if (read_line(u, buf, sizeof buf) != 0)
        return -1;
    if (!is_float && (strcmp(buf, "00") == 0 || strcmp(buf, "01") == 0))
        return push_int(u, buf[1] == '1', E3G_PY_BOOL);
    size_t n = strlen(buf);
    if (!is_float && n && buf[n - 1] == 'L')
        buf[n - 1] = '\0';
    if (is_float) {
        double x = strtod(buf, &end);
        if (end == buf || *end)
            return fail_at(u, "FLOAT argument '%s' is not a number", buf);
        return push_float(u, x);
    }
    long long x = strtoll(buf, &end, 10);
    if (end == buf || *end)
        return fail_at(u, "INT argument '%s' is not a 64-bit integer", buf);
    return push_int(u, x, E3G_PY_INT);
}

/* ---- containers ---- */

static int add_items(up *u, e3g_pyval *c, e3g_pyval **src, size_t k)
{
    if (k == 0)
        return 0;
    if ((size_t)c->n + k > (size_t)1 << 30)
        return fail_at(u, "container with more than 2^30 items: refused");
    if (charge(u, k * sizeof *c->items) != 0)
        return -1;
    c->items = e3g_realloc(c->items, ((size_t)c->n + k) * sizeof *c->items);
    memcpy(c->items + c->n, src, k * sizeof *src);
    c->n += (int)k;
    return 0;
}

/* TUPLE / LIST / DICT from the items above the topmost mark. */
static int build_from_mark(up *u, e3g_py_type type)
{
    size_t begin = 0;
    if (pop_mark(u, &begin) != 0)
        return -1;
    size_t k = u->sp - begin;
    if (type == E3G_PY_DICT && k % 2)
        return fail_at(u, "malformed pickle: %s", "DICT with an odd number of items");
    e3g_pyval *v = new_node(u, type);
    if (!v || add_items(u, v, u->stack + begin, k) != 0)
        return -1;
    if (type == E3G_PY_DICT)
        v->n /= 2;
    u->sp = begin;
    return push(u, v);
}

static int tuple_n(up *u, int k)
{
    if (u->sp < (size_t)k || (u->nmarks && u->sp - (size_t)k < u->marks[u->nmarks - 1]))
        return fail_at(u, "malformed pickle: %s", "stack underflow");
    e3g_pyval *v = new_node(u, E3G_PY_TUPLE);
    if (!v || add_items(u, v, u->stack + u->sp - k, (size_t)k) != 0)
        return -1;
    u->sp -= (size_t)k;
    return push(u, v);
}

/* APPEND(S) / SETITEM(S): items above the mark (or the top 1 / 2) go into the container below. */
static int extend(up *u, int pairs, int with_mark)
{
    size_t begin = 0;
    if (with_mark) {
        if (pop_mark(u, &begin) != 0)
            return -1;
    } else {
        size_t k = pairs ? 2 : 1;
        if (u->sp < k)
            return fail_at(u, "malformed pickle: %s", "stack underflow");
        begin = u->sp - k;
    }
    size_t floor = u->nmarks ? u->marks[u->nmarks - 1] : 0;
    if (begin <= floor) /* the container must sit above the enclosing mark */
        return fail_at(u, "malformed pickle: %s", "stack underflow");
    size_t k = u->sp - begin;
    e3g_pyval *c = u->stack[begin - 1];
    e3g_py_type want = pairs ? E3G_PY_DICT : E3G_PY_LIST;
    if (c->type != want)
        return fail_at(u, "%s into something that is not a container of that kind",
                       pairs ? "SETITEM(S)" : "APPEND(S)");
    if (pairs && k % 2)
        return fail_at(u, "malformed pickle: %s", "SETITEMS with an odd number of items");
    c->n *= pairs ? 2 : 1;
    if (add_items(u, c, u->stack + begin, k) != 0)
        return -1;
    if (pairs)
        c->n /= 2;
    u->sp = begin;
    return 0;
}

/* ---- globals: recognised by name, never imported ---- */

static int global_kind(const char *module, const char *name)
{
    static const struct { const char *module, *name; int kind; } known[] = {
        {"numpy.core.multiarray", "_reconstruct", K_RECONSTRUCT},
        {"numpy._core.multiarray", "_reconstruct", K_RECONSTRUCT},
        {"numpy.core.multiarray", "scalar", K_SCALAR},
        {"numpy._core.multiarray", "scalar", K_SCALAR},
        {"numpy.core.numeric", "_frombuffer", K_FROMBUFFER},
        {"numpy._core.numeric", "_frombuffer", K_FROMBUFFER},
        {"numpy", "ndarray", K_NDARRAY_CLASS},
        {"numpy", "dtype", K_DTYPE_CLASS},
        {"_codecs", "encode", K_CODECS_ENCODE},
        {"__builtin__", "bytes", K_BYTES_CLASS},
        {"builtins", "bytes", K_BYTES_CLASS},
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(known); i++)
        if (strcmp(module, known[i].module) == 0 && strcmp(name, known[i].name) == 0)
            return known[i].kind;
    return 0;
}

static int push_global(up *u, const char *module, const char *name, const char *opcode)
{
    int kind = global_kind(module, name);
    if (!kind) {
        return fail_at(u, "%s of '%.300s.%.300s' refused: only numpy arrays, dtypes and scalars "
                       "may be reconstructed (nothing is imported or executed)", opcode, module,
                       name);
    }
    return push(u, new_internal(u, kind));
}

static int op_global(up *u)
{
    char module[512], name[512];
    if (read_line(u, module, sizeof module) != 0 || read_line(u, name, sizeof name) != 0)
        return -1;
    return push_global(u, module, name, "GLOBAL");
}

static int op_stack_global(up *u)
{
    e3g_pyval *name = pop(u), *module = name ? pop(u) : NULL;
    if (!module)
        return -1;
    if (module->type != E3G_PY_STR || name->type != E3G_PY_STR)
        return fail_at(u, "STACK_GLOBAL needs two strings");
    return push_global(u, module->s, name->s, "STACK_GLOBAL");
}

/* INST names its class inline: refused, but named. */
static int op_inst(up *u)
{
    char module[512], name[512];
    if (read_line(u, module, sizeof module) != 0 || read_line(u, name, sizeof name) != 0)
        return -1;
    return fail_at(u, "INST of '%.300s.%.300s' refused: class instances are not supported",
                   module, name);
}

/* ---- numpy ---- */

static int is_internal(const e3g_pyval *v, int kind)
{
    return v && v->type == E3G_PY_INTERNAL && v->internal == kind;
}

static const e3g_pyval *tuple_item(const e3g_pyval *t, int i, e3g_py_type type)
{
    if (!t || (t->type != E3G_PY_TUPLE && t->type != E3G_PY_LIST) || i >= t->n)
        return NULL;
    const e3g_pyval *v = t->items[i];
    return type == E3G_PY_INTERNAL || v->type == type ? v : NULL;
}

/* numpy.dtype('f4', False, True): the descriptor, byte order settled by BUILD (default native). */
static int make_dtype(up *u, const e3g_pyval *args)
{
    const e3g_pyval *s = tuple_item(args, 0, E3G_PY_STR);
    if (!s || s->len < 2 || s->len > 4)
        return fail_at(u, "numpy.dtype: expected a descriptor like 'f4'");
    const char *d = s->s;
    char order = '=';
    if (d[0] == '<' || d[0] == '>' || d[0] == '|' || d[0] == '=')
        order = *d++;
    char kind = d[0];
    int size = atoi(d + 1);
    int ok = (kind == 'f' && (size == 4 || size == 8)) ||
             ((kind == 'i' || kind == 'u') && (size == 1 || size == 2 || size == 4 || size == 8)) ||
             (kind == 'b' && size == 1);
    if (!ok)
        return fail_at(u, "numpy dtype '%s' not supported (float32/64, ints, bool only)", s->s);
    e3g_pyval *v = new_internal(u, K_DTYPE);
    if (!v)
        return -1;
    snprintf(v->dtype, sizeof v->dtype, "%c%c%d", order, kind, size);
    return push(u, v);
}

static int elem_size(const char *dtype)
{
    return atoi(dtype + 2);
}

/* One element of raw data as a double. */
static double read_elem(const uint8_t *p, const char *dtype)
{
    int size = elem_size(dtype), big = dtype[0] == '>';
    uint64_t x = 0;
    for (int i = 0; i < size; i++)
        x |= (uint64_t)p[big ? size - 1 - i : i] << (8 * i);
    switch (dtype[1]) {
    case 'f':
        if (size == 4) {
            uint32_t w = (uint32_t)x;
            float f;
            memcpy(&f, &w, 4);
            return f;
        } else {
            double f;
            memcpy(&f, &x, 8);
            return f;
        }
    case 'i':
        if (size < 8 && (x >> (8 * size - 1)) & 1)
            x |= ~(uint64_t)0 << (8 * size);
        return (double)(int64_t)x;
    default: /* 'u', 'b' */
        return (double)x;
    }
}

/* Shape from a tuple of ints; count with overflow checks. */
static int take_shape(up *u, e3g_pyval *a, const e3g_pyval *shape)
{
    if (!shape || (shape->type != E3G_PY_TUPLE && shape->type != E3G_PY_LIST))
        return fail_at(u, "numpy array: shape is not a tuple");
    if (shape->n > E3G_PY_MAXDIM)
        return fail_at(u, "numpy array: more than %d dimensions", E3G_PY_MAXDIM);
    a->ndim = shape->n;
    a->count = 1;
    for (int k = 0; k < shape->n; k++) {
        const e3g_pyval *d = shape->items[k];
        if (d->type != E3G_PY_INT || d->i < 0 || d->i > ((int64_t)1 << 40))
            return fail_at(u, "numpy array: shape entry is not a sane size");
        a->shape[k] = d->i;
        if (d->i && a->count > ((int64_t)1 << 40) / d->i)
            return fail_at(u, "numpy array: element count is absurd");
        a->count *= d->i;
    }
    return 0;
}

/* Fills a->data (C order) from raw bytes in C or Fortran order. */
static int fill_array(up *u, e3g_pyval *a, const char *dtype, const e3g_pyval *raw, int fortran)
{
    if (!raw || raw->type != E3G_PY_BYTES)
        return fail_at(u, "numpy array: data is not a bytes object");
    int size = elem_size(dtype);
    if ((uint64_t)raw->len != (uint64_t)a->count * (uint64_t)size) {
        char what[128];
        snprintf(what, sizeof what, "%zu bytes of data for %lld elements of %d bytes", raw->len,
                 (long long)a->count, size);
        return fail_at(u, "numpy array: %s", what);
    }
    if (charge(u, (size_t)a->count * sizeof(double)) != 0)
        return -1;
    snprintf(a->dtype, sizeof a->dtype, "%s", dtype);
    if (a->dtype[0] == '=')
        a->dtype[0] = '<'; /* native order of every machine numpy pickles we read come from */
    a->data = e3g_malloc((size_t)(a->count ? a->count : 1) * sizeof(double));
    const uint8_t *p = (const uint8_t *)raw->s;
    for (int64_t c = 0; c < a->count; c++) {
        int64_t off = c;
        if (fortran && a->ndim > 1) { /* C index -> Fortran offset */
            int64_t rem = c, stride = 1;
            off = 0;
            int64_t idx[E3G_PY_MAXDIM];
            for (int k = a->ndim - 1; k >= 0; k--) {
                idx[k] = rem % a->shape[k];
                rem /= a->shape[k];
            }
            for (int k = 0; k < a->ndim; k++) {
                off += idx[k] * stride;
                stride *= a->shape[k];
            }
        }
        a->data[c] = read_elem(p + (size_t)off * (size_t)size, a->dtype);
    }
    a->type = E3G_PY_NDARRAY;
    a->internal = 0;
    return 0;
}

/* BUILD on an array from _reconstruct: state (version, shape, dtype, is_fortran, raw). */
static int build_array(up *u, e3g_pyval *a, const e3g_pyval *state)
{
    int off = state && (state->type == E3G_PY_TUPLE) && state->n == 5 ? 1 : 0;
    if (!state || state->type != E3G_PY_TUPLE || state->n != 4 + off)
        return fail_at(u, "numpy array: BUILD state is not numpy's 5-tuple");
    const e3g_pyval *dt = state->items[1 + off];
    const e3g_pyval *fort = state->items[2 + off];
    if (!is_internal(dt, K_DTYPE))
        return fail_at(u, "numpy array: BUILD state has no dtype");
    if (fort->type != E3G_PY_BOOL && fort->type != E3G_PY_INT)
        return fail_at(u, "numpy array: is_fortran is not a bool");
    if (take_shape(u, a, state->items[off]) != 0)
        return -1;
    return fill_array(u, a, dt->dtype, state->items[3 + off], fort->i != 0);
}

/* BUILD on a dtype: state (3 or 4, '<'|'>'|'|'|'=', ...) sets the byte order. */
static int build_dtype(up *u, e3g_pyval *d, const e3g_pyval *state)
{
    const e3g_pyval *order = tuple_item(state, 1, E3G_PY_STR);
    if (!order || order->len != 1 || !strchr("<>|=", order->s[0]))
        return fail_at(u, "numpy dtype: BUILD state has no byte order");
    d->dtype[0] = order->s[0];
    return 0;
}

static int op_build(up *u)
{
    e3g_pyval *state = pop(u), *obj = state ? top(u) : NULL;
    if (!obj)
        return -1;
    if (is_internal(obj, K_UNBUILT_ARRAY))
        return build_array(u, obj, state);
    if (is_internal(obj, K_DTYPE))
        return build_dtype(u, obj, state);
    return fail_at(u, "BUILD on something that is not a numpy array or dtype: refused");
}

/* _codecs.encode(str, 'latin1'): protocol 2's spelling of bytes. */
static int codecs_encode(up *u, const e3g_pyval *args)
{
    const e3g_pyval *s = tuple_item(args, 0, E3G_PY_STR), *enc = tuple_item(args, 1, E3G_PY_STR);
    if (!s || !enc || (strcmp(enc->s, "latin1") != 0 && strcmp(enc->s, "latin-1") != 0))
        return fail_at(u, "_codecs.encode: only (str, 'latin1') is supported");
    uint8_t *out = e3g_malloc(s->len + 1);
    size_t n = 0;
    const uint8_t *p = (const uint8_t *)s->s, *end = p + s->len;
    while (p < end) { /* UTF-8 of code points < 256: one or two bytes */
        if (p[0] < 0x80) {
            out[n++] = *p++;
        } else if ((p[0] & 0xE0) == 0xC0 && p[0] <= 0xC3 && p + 1 < end &&
                   (p[1] & 0xC0) == 0x80) {
            out[n++] = (uint8_t)(((p[0] & 0x1F) << 6) | (p[1] & 0x3F));
            p += 2;
        } else {
            free(out);
            return fail_at(u, "_codecs.encode: string is not latin-1");
        }
    }
    e3g_pyval *v = make_string(u, E3G_PY_BYTES, out, n);
    free(out);
    return push(u, v);
}

static int reconstruct(up *u, const e3g_pyval *args)
{
    const e3g_pyval *cls = tuple_item(args, 0, E3G_PY_INTERNAL);
    if (!is_internal(cls, K_NDARRAY_CLASS))
        return fail_at(u, "_reconstruct: only numpy.ndarray can be reconstructed");
    return push(u, new_internal(u, K_UNBUILT_ARRAY));
}

/* scalar(dtype, bytes): a 0-d array. */
static int scalar(up *u, const e3g_pyval *args)
{
    const e3g_pyval *dt = tuple_item(args, 0, E3G_PY_INTERNAL);
    if (!is_internal(dt, K_DTYPE))
        return fail_at(u, "numpy scalar: expected (dtype, bytes)");
    e3g_pyval *a = new_node(u, E3G_PY_INTERNAL);
    if (!a)
        return -1;
    a->ndim = 0, a->count = 1;
    if (fill_array(u, a, dt->dtype, tuple_item(args, 1, E3G_PY_BYTES), 0) != 0)
        return -1;
    return push(u, a);
}

/* _frombuffer(buffer, dtype, shape, order): protocol 5's in-band arrays. */
static int frombuffer(up *u, const e3g_pyval *args)
{
    const e3g_pyval *dt = tuple_item(args, 1, E3G_PY_INTERNAL);
    const e3g_pyval *order = tuple_item(args, 3, E3G_PY_STR);
    if (!is_internal(dt, K_DTYPE) || !order)
        return fail_at(u, "numpy _frombuffer: expected (buffer, dtype, shape, order)");
    e3g_pyval *a = new_node(u, E3G_PY_INTERNAL);
    if (!a || take_shape(u, a, tuple_item(args, 2, E3G_PY_INTERNAL)) != 0)
        return -1;
    if (fill_array(u, a, dt->dtype, tuple_item(args, 0, E3G_PY_BYTES), order->s[0] == 'F') != 0)
        return -1;
    return push(u, a);
}

static int op_reduce(up *u)
{
    e3g_pyval *args = pop(u), *fn = args ? pop(u) : NULL;
    if (!fn)
        return -1;
    if (args->type != E3G_PY_TUPLE)
        return fail_at(u, "REDUCE: arguments are not a tuple");
    if (fn->type != E3G_PY_INTERNAL)
        return fail_at(u, "REDUCE of something that is not a recognised numpy function");
    switch (fn->internal) {
    case K_RECONSTRUCT: return reconstruct(u, args);
    case K_SCALAR: return scalar(u, args);
    case K_FROMBUFFER: return frombuffer(u, args);
    case K_DTYPE_CLASS: return make_dtype(u, args);
    case K_CODECS_ENCODE: return codecs_encode(u, args);
    case K_BYTES_CLASS:
        if (args->n != 0)
            return fail_at(u, "REDUCE of bytes: only bytes() (empty) is supported");
        return push(u, make_string(u, E3G_PY_BYTES, "", 0));
    default: return fail_at(u, "REDUCE of a numpy object that is not callable here");
    }
}

/* ---- the opcode loop ---- */

static int op_refused(up *u, const char *name)
{
    return fail_at(u, "opcode %s refused: not supported by the restricted unpickler", name);
}

static int op_binput(up *u, int k)
{
    if (need(u, (size_t)k) != 0)
        return -1;
    return memo_put(u, read_le(u, k));
}

static int op_binget(up *u, int k)
{
    if (need(u, (size_t)k) != 0)
        return -1;
    return memo_get(u, read_le(u, k));
}

static int op_text_memo(up *u, int put)
{
    char buf[64], *end;
    if (read_line(u, buf, sizeof buf) != 0)
        return -1;
    unsigned long long idx = strtoull(buf, &end, 10);
    if (end == buf || *end)
        return fail_at(u, "memo index '%s' is not a number", buf);
    return put ? memo_put(u, idx) : memo_get(u, idx);
}

static int op_binint(up *u, int k)
{
    if (need(u, (size_t)k) != 0)
        return -1;
    uint64_t x = read_le(u, k);
    int64_t v = k == 4 ? (int64_t)(int32_t)(uint32_t)x : (int64_t)x;
    return push_int(u, v, E3G_PY_INT);
}

static int op_binfloat(up *u)
{
    if (need(u, 8) != 0)
        return -1;
    uint64_t x = 0;
    for (int i = 0; i < 8; i++) /* big-endian */
        x = (x << 8) | u->b[u->pos + i];
    u->pos += 8;
    double f;
    memcpy(&f, &x, 8);
    return push_float(u, f);
}

static int op_skip(up *u, int k)
{
    if (need(u, (size_t)k) != 0)
        return -1;
    u->pos += (size_t)k;
    return 0;
}

static int op_pop(up *u)
{
    /* POP of a MARK itself (Python allows it) */
    if (u->nmarks && u->marks[u->nmarks - 1] == u->sp) {
        u->nmarks--;
        return 0;
    }
    return pop(u) ? 0 : -1;
}

static int op_pop_mark(up *u)
{
    size_t begin = 0;
    if (pop_mark(u, &begin) != 0)
        return -1;
    u->sp = begin;
    return 0;
}

static int op_dup(up *u)
{
    e3g_pyval *v = top(u);
    return v ? push(u, v) : -1;
}

static int op_empty(up *u, e3g_py_type type)
{
    return push(u, new_node(u, type));
}

static int op_proto(up *u)
{
    if (need(u, 1) != 0)
        return -1;
    int v = u->b[u->pos++];
    if (v < 2 || v > 5) {
        char what[16];
        snprintf(what, sizeof what, "%d", v);
        return fail_at(u, "pickle protocol %s: expected 2 to 5", what);
    }
    return 0;
}

/* One opcode; 1 at STOP. */
static int step(up *u)
{
    u->op_pos = u->pos;
    uint8_t op = u->b[u->pos++];
    switch (op) {
    case 0x80: return op_proto(u);
    case 0x95: return op_skip(u, 8); /* FRAME: a length hint only */
    case '.': return 1;
    case '(': return push_mark(u);
    case '0': return op_pop(u);
    case '1': return op_pop_mark(u);
    case '2': return op_dup(u);
    case 'N': return op_empty(u, E3G_PY_NONE);
    case 0x88: return push_int(u, 1, E3G_PY_BOOL);
    case 0x89: return push_int(u, 0, E3G_PY_BOOL);
    case 'I': return push_text_number(u, 0);
    case 'L': return push_text_number(u, 0);
    case 'F': return push_text_number(u, 1);
    case 'J': return op_binint(u, 4);
    case 'K': return op_binint(u, 1);
    case 'M': return op_binint(u, 2);
    case 0x8a: return push_long(u, 1);
    case 0x8b: return push_long(u, 4);
    case 'G': return op_binfloat(u);
    case 0x8c: return push_counted(u, 1, E3G_PY_STR);
    case 'X': return push_counted(u, 4, E3G_PY_STR);
    case 0x8d: return push_counted(u, 8, E3G_PY_STR);
    case 'U': return push_counted(u, 1, E3G_PY_STR);
    case 'T': return push_counted(u, 4, E3G_PY_STR);
    case 'C': return push_counted(u, 1, E3G_PY_BYTES);
    case 'B': return push_counted(u, 4, E3G_PY_BYTES);
    case 0x8e: return push_counted(u, 8, E3G_PY_BYTES);
    case 0x96: return push_counted(u, 8, E3G_PY_BYTES); /* BYTEARRAY8 */
    case '}': return op_empty(u, E3G_PY_DICT);
    case ']': return op_empty(u, E3G_PY_LIST);
    case ')': return op_empty(u, E3G_PY_TUPLE);
    case 't': return build_from_mark(u, E3G_PY_TUPLE);
    case 'l': return build_from_mark(u, E3G_PY_LIST);
    case 'd': return build_from_mark(u, E3G_PY_DICT);
    case 0x85: return tuple_n(u, 1);
    case 0x86: return tuple_n(u, 2);
    case 0x87: return tuple_n(u, 3);
    case 'a': return extend(u, 0, 0);
    case 'e': return extend(u, 0, 1);
    case 's': return extend(u, 1, 0);
    case 'u': return extend(u, 1, 1);
    case 0x94: return memo_put(u, u->memo_len); /* MEMOIZE */
    case 'q': return op_binput(u, 1);
    case 'r': return op_binput(u, 4);
    case 'p': return op_text_memo(u, 1);
    case 'h': return op_binget(u, 1);
    case 'j': return op_binget(u, 4);
    case 'g': return op_text_memo(u, 0);
    case 'c': return op_global(u);
    case 0x93: return op_stack_global(u);
    case 'R': return op_reduce(u);
    case 'b': return op_build(u);
    case 'i': return op_inst(u);
    case 'o': return op_refused(u, "OBJ");
    case 0x81: return op_refused(u, "NEWOBJ");
    case 0x92: return op_refused(u, "NEWOBJ_EX");
    case 0x82: case 0x83: case 0x84: return op_refused(u, "EXT1/EXT2/EXT4");
    case 'P': return op_refused(u, "PERSID");
    case 'Q': return op_refused(u, "BINPERSID");
    case 0x97: return op_refused(u, "NEXT_BUFFER");
    case 0x98: return op_refused(u, "READONLY_BUFFER");
    case 0x8f: case 0x90: case 0x91: return op_refused(u, "EMPTY_SET/ADDITEMS/FROZENSET");
    case 'S': case 'V': return op_refused(u, "STRING/UNICODE (protocol 0 text)");
    default: {
        char what[16];
        snprintf(what, sizeof what, "0x%02x", op);
        return fail_at(u, "unknown opcode %s", what);
    }
    }
}

/* Every value reachable from the root is finished (no bare numpy class or half-built array). */
static int check_finished(up *u, e3g_pyval *root)
{
    size_t cap = 64, n = 0;
    e3g_pyval **todo = e3g_malloc(cap * sizeof *todo);
    int rc = 0; /* visited nodes carry a temporary tag bit in ->internal */
    todo[n++] = root;
    root->internal |= 0x100;
    while (n && rc == 0) {
        e3g_pyval *v = todo[--n];
        if (v->type == E3G_PY_INTERNAL) {
            rc = e3g_fail(u->err, "%s: the pickle holds a numpy object that is not an array "
                          "(a bare class, dtype or unbuilt array)", u->name);
            break;
        }
        int k = v->type == E3G_PY_DICT ? 2 * v->n : (v->type == E3G_PY_LIST ||
                                                      v->type == E3G_PY_TUPLE) ? v->n : 0;
        for (int i = 0; i < k; i++) {
            e3g_pyval *c = v->items[i];
            if (c->internal & 0x100)
                continue;
            c->internal |= 0x100;
            if (n == cap) {
                cap *= 2;
                todo = e3g_realloc(todo, cap * sizeof *todo);
            }
            todo[n++] = c;
        }
    }
    for (size_t i = 0; i < u->doc->nnodes; i++)
        u->doc->nodes[i]->internal &= ~0x100;
    free(todo);
    return rc;
}

static int run(up *u)
{
    while (u->pos < u->n) {
        int rc = step(u);
        if (rc < 0)
            return -1;
        if (rc == 1) {
            e3g_pyval *root = pop(u);
            if (!root)
                return -1;
            if (check_finished(u, root) != 0)
                return -1;
            u->doc->root = root;
            return 0;
        }
    }
    return e3g_fail(u->err, "%s: truncated: %zu bytes and no STOP opcode", u->name, u->n);
}

int e3g_unpickle(const void *buf, size_t n, const char *name, e3g_pickle **out, e3g_err *err)
{
    *out = NULL;
    up u = {.b = buf, .n = n, .name = name, .err = err};
    u.doc = e3g_calloc(1, sizeof *u.doc);
    u.doc->limit = n > ((size_t)4 << 20) ? 16 * n : (size_t)64 << 20;
    if (n == 0 || u.b[0] != 0x80) {
        e3g_pickle_free(u.doc);
        return e3g_fail(err, "%s: not a pickle of protocol 2 or later (no PROTO opcode first)",
                        name);
    }
    int rc = run(&u);
    free(u.stack);
    free(u.marks);
    free(u.memo);
    if (rc != 0) {
        e3g_pickle_free(u.doc);
        return -1;
    }
    *out = u.doc;
    return 0;
}

int e3g_unpickle_file(const char *path, e3g_pickle **out, e3g_err *err)
{
    char *data;
    size_t n;
    *out = NULL;
    if (e3g_read_file(path, &data, &n, err) != 0)
        return -1;
    int rc = e3g_unpickle(data, n, path, out, err);
    free(data);
    return rc;
}

const e3g_pyval *e3g_py_dict_get(const e3g_pyval *dict, const char *key)
{
    if (!dict || dict->type != E3G_PY_DICT)
        return NULL;
    for (int i = 0; i < dict->n; i++) {
        const e3g_pyval *k = dict->items[2 * i];
        if (k->type == E3G_PY_STR && strcmp(k->s, key) == 0)
            return dict->items[2 * i + 1];
    }
    return NULL;
}

static int scalar_number(const e3g_pyval *v, double *x)
{
    switch (v->type) {
    case E3G_PY_BOOL:
    case E3G_PY_INT: *x = (double)v->i; return 0;
    case E3G_PY_FLOAT: *x = v->f; return 0;
    default: return -1;
    }
}

int64_t e3g_py_numbers(const e3g_pyval *v, double *out, int64_t cap)
{
    if (!v)
        return -1;
    if (v->type == E3G_PY_NDARRAY) {
        for (int64_t i = 0; i < v->count && i < cap; i++)
            out[i] = v->data[i];
        return v->count;
    }
    if (v->type == E3G_PY_LIST || v->type == E3G_PY_TUPLE) {
        int64_t n = 0;
        for (int i = 0; i < v->n; i++) { /* nested lists flatten, as numpy.asarray would */
            double tmp;
            const e3g_pyval *c = v->items[i];
            if (scalar_number(c, &tmp) == 0) {
                if (n < cap)
                    out[n] = tmp;
                n++;
                continue;
            }
            if (c->type != E3G_PY_LIST && c->type != E3G_PY_TUPLE && c->type != E3G_PY_NDARRAY)
                return -1;
            int64_t k = e3g_py_numbers(c, n < cap ? out + n : out, n < cap ? cap - n : 0);
            if (k < 0)
                return -1;
            n += k;
        }
        return n;
    }
    double x;
    if (scalar_number(v, &x) != 0)
        return -1;
    if (cap > 0)
        out[0] = x;
    return 1;
}
