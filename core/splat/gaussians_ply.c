/* gaussians_ply.c — reads and writes the Inria 3DGS PLY layout (see gaussians_ply.h): a small
 * general PLY header parser (elements, scalar and list properties, every scalar type), a row
 * cursor over binary little-endian or ASCII data that reads or skips each value, and the mapping
 * of the needed vertex properties to e3g_gaussians with the activations applied. It does not
 * read meshes or big-endian files, and never trusts a count before checking it against the
 * bytes actually there. */
#include "gaussians_ply.h"

#include "fsutil.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- header --------------------------------------------------------------------------------- */

typedef enum { PLY_I8, PLY_U8, PLY_I16, PLY_U16, PLY_I32, PLY_U32, PLY_F32, PLY_F64 } ply_type;

static const struct {
    const char *name, *alias;
    int size;
} ply_types[] = {
    {"char", "int8", 1},   {"uchar", "uint8", 1},   {"short", "int16", 2},
    {"ushort", "uint16", 2}, {"int", "int32", 4},   {"uint", "uint32", 4},
    {"float", "float32", 4}, {"double", "float64", 8},
};

typedef struct ply_prop {
    char name[64];
    ply_type type;       /* scalar type, or the item type of a list */
    int is_list;
    ply_type count_type; /* lists only */
} ply_prop;

typedef struct ply_elem {
    char name[64];
    int64_t count;
    int nprops;
    ply_prop *props;
} ply_elem;

typedef enum { PLY_BINARY_LE, PLY_ASCII } ply_format;

typedef struct ply_header {
    ply_format format;
    int nelems;
    ply_elem *elems;
    size_t data_offset; /* first byte after "end_header\n" */
} ply_header;

static void header_free(ply_header *h)
{
    for (int i = 0; i < h->nelems; i++)
        free(h->elems[i].props);
    free(h->elems);
    h->elems = NULL;
    h->nelems = 0;
}

static int parse_type(const char *s, ply_type *t)
{
    for (size_t i = 0; i < E3G_ARRAY_LEN(ply_types); i++)
        if (strcmp(s, ply_types[i].name) == 0 || strcmp(s, ply_types[i].alias) == 0) {
            *t = (ply_type)i;
            return 0;
        }
    return -1;
}

/* Splits a header line (already NUL-terminated, no newline) into at most `max` tokens. */
static int tokenize(char *line, char **tok, int max)
{
    int n = 0;
    for (char *save = NULL, *p = strtok_r(line, " \t\r", &save); p && n < max;
         p = strtok_r(NULL, " \t\r", &save))
        tok[n++] = p;
    return n;
}

static int header_format(const char *path, char **tok, int nt, ply_header *h, e3g_err *err)
{
    if (nt != 3 || strcmp(tok[2], "1.0") != 0)
        return e3g_fail(err, "%s: PLY header: malformed 'format' line (expected 'format "
                             "binary_little_endian 1.0' or 'format ascii 1.0')", path);
    if (strcmp(tok[1], "binary_little_endian") == 0)
        h->format = PLY_BINARY_LE;
    else if (strcmp(tok[1], "ascii") == 0)
        h->format = PLY_ASCII;
    else if (strcmp(tok[1], "binary_big_endian") == 0)
        return e3g_fail(err, "%s: PLY format binary_big_endian is not supported (expected "
                             "binary_little_endian or ascii; convert the file)", path);
    else
        return e3g_fail(err, "%s: PLY header: unknown format '%s' (expected "
                             "binary_little_endian or ascii)", path, tok[1]);
    return 0;
}

static int header_element(const char *path, char **tok, int nt, ply_header *h, e3g_err *err)
{
    char *end;
    long long count = nt == 3 ? strtoll(tok[2], &end, 10) : -1;
    if (nt != 3 || *end || count < 0 || strlen(tok[1]) >= sizeof h->elems->name)
        return e3g_fail(err, "%s: PLY header: malformed 'element' line (expected 'element NAME "
                             "COUNT' with COUNT >= 0)", path);
    for (int i = 0; i < h->nelems; i++)
        if (strcmp(h->elems[i].name, tok[1]) == 0)
            return e3g_fail(err, "%s: PLY header: element '%s' declared twice", path, tok[1]);
    h->elems = e3g_realloc(h->elems, (size_t)(h->nelems + 1) * sizeof *h->elems);
    ply_elem *e = &h->elems[h->nelems++];
    memset(e, 0, sizeof *e);
    snprintf(e->name, sizeof e->name, "%s", tok[1]);
    e->count = count;
    return 0;
}

static int header_property(const char *path, char **tok, int nt, ply_header *h, e3g_err *err)
{
    if (h->nelems == 0)
        return e3g_fail(err, "%s: PLY header: 'property' before any 'element'", path);
    ply_elem *e = &h->elems[h->nelems - 1];
    ply_prop p = {0};
    const char *name;
    if (nt == 5 && strcmp(tok[1], "list") == 0) {
        p.is_list = 1;
        if (parse_type(tok[2], &p.count_type) != 0 || parse_type(tok[3], &p.type) != 0 ||
            p.count_type == PLY_F32 || p.count_type == PLY_F64)
            return e3g_fail(err, "%s: PLY header: element '%s': bad list property types '%s %s'",
                            path, e->name, tok[2], tok[3]);
        name = tok[4];
    } else if (nt == 3 && parse_type(tok[1], &p.type) == 0) {
        name = tok[2];
    } else {
        return e3g_fail(err, "%s: PLY header: element '%s': malformed property line (expected "
                             "'property TYPE NAME' or 'property list CTYPE TYPE NAME' with a PLY "
                             "scalar type)", path, e->name);
    }
    if (strlen(name) >= sizeof p.name)
        return e3g_fail(err, "%s: PLY header: property name too long", path);
    for (int i = 0; i < e->nprops; i++)
        if (strcmp(e->props[i].name, name) == 0)
            return e3g_fail(err, "%s: PLY header: element '%s': property '%s' declared twice",
                            path, e->name, name);
    snprintf(p.name, sizeof p.name, "%s", name);
    e->props = e3g_realloc(e->props, (size_t)(e->nprops + 1) * sizeof *e->props);
    e->props[e->nprops++] = p;
    return 0;
}

/* One header line (after the magic). Sets *done at end_header. */
static int header_line(const char *path, char *line, ply_header *h, int *have_format, int *done,
                       e3g_err *err)
{
    char *tok[8];
    int nt = tokenize(line, tok, 8);
    if (nt == 0)
        return 0;
    if (strcmp(tok[0], "comment") == 0 || strcmp(tok[0], "obj_info") == 0)
        return 0;
    if (strcmp(tok[0], "end_header") == 0) {
        *done = 1;
        return 0;
    }
    if (strcmp(tok[0], "format") == 0) {
        *have_format = 1;
        return header_format(path, tok, nt, h, err);
    }
    if (!*have_format)
        return e3g_fail(err, "%s: PLY header: expected the 'format' line right after 'ply', got "
                             "'%s'", path, tok[0]);
    if (strcmp(tok[0], "element") == 0)
        return header_element(path, tok, nt, h, err);
    if (strcmp(tok[0], "property") == 0)
        return header_property(path, tok, nt, h, err);
    return e3g_fail(err, "%s: PLY header: unknown keyword '%s'", path, tok[0]);
}

/* Parses the header; on success h->data_offset points at the first data byte. */
static int header_parse(const char *buf, size_t n, const char *path, ply_header *h, e3g_err *err)
{
    memset(h, 0, sizeof *h);
    if (n < 4 || memcmp(buf, "ply", 3) != 0 || (buf[3] != '\n' && buf[3] != '\r'))
        return e3g_fail(err, "%s: not a PLY file (bad magic: expected the first line 'ply')",
                        path);
    size_t pos = buf[3] == '\r' && n > 4 && buf[4] == '\n' ? 5 : 4;
    int have_format = 0, done = 0;
    char line[4096];
    while (!done) {
        const char *nl = memchr(buf + pos, '\n', n - pos);
        if (!nl) {
            header_free(h);
            return e3g_fail(err, "%s: PLY header without 'end_header' (file ends inside the "
                                 "header)", path);
        }
        size_t len = (size_t)(nl - (buf + pos));
        if (len >= sizeof line) {
            header_free(h);
            return e3g_fail(err, "%s: PLY header: line of %zu bytes (expected a short line; is "
                                 "'end_header' missing?)", path, len);
        }
        memcpy(line, buf + pos, len);
        line[len] = 0;
        pos += len + 1;
        if (header_line(path, line, h, &have_format, &done, err) != 0) {
            header_free(h);
            return -1;
        }
    }
    if (!have_format) {
        header_free(h);
        return e3g_fail(err, "%s: PLY header has no 'format' line", path);
    }
    h->data_offset = pos;
    return 0;
}

/* ---- data cursor ---------------------------------------------------------------------------- */

/* Reads values of one row after another. Binary: a byte pointer. ASCII: one line per row, its
 * tokens consumed in order. */
typedef struct ply_cursor {
    const char *path;
    ply_format format;
    const unsigned char *p, *end;
    /* ASCII state */
    int64_t line_no;
    const char *tok; /* next unread character of the current row's line */
    const char *line_end;
} ply_cursor;

static double load_le(const unsigned char *p, ply_type t)
{
    uint64_t u = 0;
    for (int i = ply_types[t].size - 1; i >= 0; i--)
        u = u << 8 | p[i];
    switch (t) {
    case PLY_I8: return (int8_t)u;
    case PLY_U8: return (uint8_t)u;
    case PLY_I16: return (int16_t)u;
    case PLY_U16: return (uint16_t)u;
    case PLY_I32: return (int32_t)u;
    case PLY_U32: return (uint32_t)u;
    case PLY_F32: { uint32_t b = (uint32_t)u; float f; memcpy(&f, &b, 4); return f; }
    case PLY_F64: { double d; memcpy(&d, &u, 8); return d; }
    }
    return 0;
}

/* Starts a row. ASCII: finds the next non-blank line. Returns -1 when the data has ended. */
static int cursor_row_begin(ply_cursor *c)
{
    if (c->format == PLY_BINARY_LE)
        return c->p < c->end ? 0 : -1;
    while (c->p < c->end) {
        const unsigned char *nl = memchr(c->p, '\n', (size_t)(c->end - c->p));
        const unsigned char *le = nl ? nl : c->end;
        c->line_no++;
        c->tok = (const char *)c->p;
        c->line_end = (const char *)le;
        c->p = nl ? nl + 1 : c->end;
        const char *q = c->tok;
        while (q < c->line_end && (*q == ' ' || *q == '\t' || *q == '\r'))
            q++;
        if (q < c->line_end)
            return 0;
    }
    return -1;
}

/* Reads the next value of the row. Returns -1 when the row (ASCII) or the data (binary) ends, or
 * when an ASCII token is not a number (*bad set). */
static int cursor_read(ply_cursor *c, ply_type t, double *v, int *bad)
{
    *bad = 0;
    if (c->format == PLY_BINARY_LE) {
        int sz = ply_types[t].size;
        if (c->end - c->p < sz)
            return -1;
        *v = load_le(c->p, t);
        c->p += sz;
        return 0;
    }
    const char *q = c->tok;
    while (q < c->line_end && (*q == ' ' || *q == '\t' || *q == '\r'))
        q++;
    if (q >= c->line_end)
        return -1;
    char buf[64];
    size_t len = 0;
    while (q + len < c->line_end && q[len] != ' ' && q[len] != '\t' && q[len] != '\r')
        len++;
    if (len >= sizeof buf) {
        *bad = 1;
        return -1;
    }
    memcpy(buf, q, len);
    buf[len] = 0;
    char *end;
    *v = strtod(buf, &end);
    c->tok = q + len;
    if (*end) {
        *bad = 1;
        return -1;
    }
    return 0;
}

/* Ends an ASCII row: nothing but blanks may remain on the line. */
static int cursor_row_end(ply_cursor *c)
{
    if (c->format == PLY_BINARY_LE)
        return 0;
    for (const char *q = c->tok; q < c->line_end; q++)
        if (*q != ' ' && *q != '\t' && *q != '\r')
            return -1;
    return 0;
}

/* ---- elements ------------------------------------------------------------------------------- */

static int elem_fixed_stride(const ply_elem *e, size_t *stride)
{
    size_t s = 0;
    for (int i = 0; i < e->nprops; i++) {
        if (e->props[i].is_list)
            return 0;
        s += (size_t)ply_types[e->props[i].type].size;
    }
    *stride = s;
    return 1;
}

/* Bounds a declared count by the bytes left, before anything is allocated or walked. */
static int check_room(ply_cursor *c, const ply_elem *e, e3g_err *err)
{
    size_t left = (size_t)(c->end - c->p), stride;
    if (c->format == PLY_BINARY_LE && elem_fixed_stride(e, &stride)) {
        if (stride > 0 && (uint64_t)e->count > left / stride)
            return e3g_fail(err, "%s: truncated data: element '%s' needs %lld rows x %zu bytes = "
                                 "%.0f bytes, the file has %zu left", c->path, e->name,
                            (long long)e->count, stride, (double)e->count * (double)stride, left);
        return 0;
    }
    /* A row takes at least one byte per value (ASCII: a digit and a separator). */
    size_t min_row = c->format == PLY_ASCII ? 2 * (size_t)(e->nprops > 0 ? e->nprops : 1) : 1;
    if (e->nprops > 0 && (uint64_t)e->count > left / min_row + 1)
        return e3g_fail(err, "%s: truncated data: element '%s' declares %lld rows, the file has "
                             "only %zu bytes left", c->path, e->name, (long long)e->count, left);
    return 0;
}

static int row_error(ply_cursor *c, const ply_elem *e, int64_t row, const ply_prop *p, int bad,
                     e3g_err *err)
{
    if (c->format == PLY_ASCII && bad)
        return e3g_fail(err, "%s: line %lld: element '%s' row %lld property '%s': not a number",
                        c->path, (long long)c->line_no, e->name, (long long)row, p->name);
    if (c->format == PLY_ASCII) /* the line ended; a missing line is cursor_row_begin's case */
        return e3g_fail(err, "%s: line %lld: element '%s' row %lld: too few values (ends before "
                             "property '%s')", c->path, (long long)c->line_no, e->name,
                        (long long)row, p->name);
    return e3g_fail(err, "%s: truncated data: element '%s' has %lld rows, the data ends in row "
                         "%lld (property '%s')", c->path, e->name, (long long)e->count,
                    (long long)row, p->name);
}

/* Walks rows [row0, row0 + count) of element e (row numbers only name rows in messages). For
 * each scalar property with slot[k] >= 0 the value goes to out[(row - row0) * nslots + slot[k]];
 * out may be NULL (skip). */
static int read_rows(ply_cursor *c, const ply_elem *e, int64_t row0, int64_t count,
                     const int *slot, int nslots, double *out, e3g_err *err)
{
    for (int64_t r = row0; r < row0 + count && e->nprops > 0; r++) {
        if (cursor_row_begin(c) != 0)
            return e3g_fail(err, "%s: truncated data: expected %lld rows of element '%s', the "
                                 "data ends after %lld", c->path, (long long)e->count, e->name,
                            (long long)r);
        for (int k = 0; k < e->nprops; k++) {
            const ply_prop *p = &e->props[k];
            double v;
            int bad;
            if (cursor_read(c, p->is_list ? p->count_type : p->type, &v, &bad) != 0)
                return row_error(c, e, r, p, bad, err);
            if (!p->is_list) {
                if (out && slot[k] >= 0)
                    out[(r - row0) * nslots + slot[k]] = v;
                continue;
            }
            if (v < 0 || v > 1e6)
                return e3g_fail(err, "%s: element '%s' row %lld: list '%s' has length %g",
                                c->path, e->name, (long long)r, p->name, v);
            for (int64_t j = 0, len = (int64_t)v; j < len; j++)
                if (cursor_read(c, p->type, &v, &bad) != 0)
                    return row_error(c, e, r, p, bad, err);
        }
        if (cursor_row_end(c) != 0)
            return e3g_fail(err, "%s: line %lld: count mismatch: element '%s' row %lld has more "
                                 "values than its %d properties", c->path, (long long)c->line_no,
                            e->name, (long long)r, e->nprops);
    }
    return 0;
}

/* Skips a whole element. */
static int skip_element(ply_cursor *c, const ply_elem *e, e3g_err *err)
{
    if (check_room(c, e, err) != 0)
        return -1;
    return read_rows(c, e, 0, e->count, NULL, 0, NULL, err);
}

/* After the last element nothing may remain (blank lines aside in ASCII). */
static int check_end(ply_cursor *c, e3g_err *err)
{
    if (c->format == PLY_BINARY_LE) {
        if (c->p != c->end)
            return e3g_fail(err, "%s: count mismatch: %zu bytes follow the last element the "
                                 "header declares", c->path, (size_t)(c->end - c->p));
        return 0;
    }
    if (cursor_row_begin(c) == 0)
        return e3g_fail(err, "%s: line %lld: count mismatch: more data lines than the header's "
                             "element counts", c->path, (long long)c->line_no);
    return 0;
}

/* ---- the vertex element --------------------------------------------------------------------- */

/* The needed vertex properties, in the order of the per-row slots. f_rest_* follow. */
static const char *const needed[] = {
    "x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
    "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
};
enum { S_X = 0, S_DC = 3, S_OP = 6, S_SCALE = 7, S_ROT = 10, S_NEEDED = 14 };

/* Index of f_rest_K (K >= 0), or -1 when the name is not of that form. */
static int f_rest_index(const char *name)
{
    if (strncmp(name, "f_rest_", 7) != 0 || !name[7])
        return -1;
    char *end;
    long k = strtol(name + 7, &end, 10);
    /* Only the canonical spelling: no sign, no leading zeros. */
    int canonical = name[7] >= '0' && name[7] <= '9' && (name[7] != '0' || !name[8]);
    return *end || !canonical || k > 100000 ? -1 : (int)k;
}

/* Maps the vertex element's properties to slots; sets *nrest to the f_rest count. */
static int map_vertex(const char *path, const ply_elem *e, int *slot, int *nrest, e3g_err *err)
{
    int have[S_NEEDED] = {0};
    int max_rest = -1, count_rest = 0;
    for (int k = 0; k < e->nprops; k++) {
        slot[k] = -1;
        for (int s = 0; s < S_NEEDED; s++)
            if (strcmp(e->props[k].name, needed[s]) == 0)
                slot[k] = s, have[s] = 1;
        int r = f_rest_index(e->props[k].name);
        if (r >= 0) {
            slot[k] = S_NEEDED + r;
            max_rest = r > max_rest ? r : max_rest;
            count_rest++;
        }
        if (slot[k] >= 0 && e->props[k].is_list)
            return e3g_fail(err, "%s: vertex property '%s' is a list (expected a scalar)", path,
                            e->props[k].name);
    }
    for (int s = 0; s < S_NEEDED; s++)
        if (!have[s])
            return e3g_fail(err, "%s: vertex element is missing property '%s' (the Inria 3DGS "
                                 "layout needs x y z f_dc_0..2 opacity scale_0..2 rot_0..3)",
                            path, needed[s]);
    if (count_rest != max_rest + 1)
        return e3g_fail(err, "%s: vertex properties f_rest_*: %d present but the highest is "
                             "f_rest_%d (expected f_rest_0..f_rest_K without gaps)", path,
                        count_rest, max_rest);
    *nrest = count_rest;
    return 0;
}

static const char *slot_name(int s, char buf[32])
{
    if (s < S_NEEDED)
        return needed[s];
    snprintf(buf, 32, "f_rest_%d", s - S_NEEDED);
    return buf;
}

/* Applies the activations of one row and checks it. */
static int convert_row(const char *path, int64_t i, const double *v, int nrest, e3g_gaussians *g,
                       e3g_err *err)
{
    char nb[32];
    for (int s = 0; s < S_NEEDED + nrest; s++) {
        if (!isfinite(v[s]))
            return e3g_fail(err, "%s: vertex %lld property '%s' is %s (expected a finite number)",
                            path, (long long)i, slot_name(s, nb), isnan(v[s]) ? "NaN" : "Inf");
        if (fabs(v[s]) > FLT_MAX) /* a double property or ASCII text beyond float */
            return e3g_fail(err, "%s: vertex %lld property '%s' = %g is out of the float range",
                            path, (long long)i, slot_name(s, nb), v[s]);
    }
    for (int k = 0; k < 3; k++) {
        g->pos[3 * i + k] = (float)v[S_X + k];
        g->rgb[3 * i + k] = e3g_sh0_to_rgb((float)v[S_DC + k]);
        double sc = exp((double)(float)v[S_SCALE + k]);
        if (!((float)sc <= FLT_MAX))
            return e3g_fail(err, "%s: vertex %lld property 'scale_%d' = %g: exp overflows a float "
                                 "(expected a log scale below 88)", path, (long long)i, k,
                            v[S_SCALE + k]);
        g->scale[3 * i + k] = (float)sc;
    }
    g->opacity[i] = (float)(1.0 / (1.0 + exp(-(double)(float)v[S_OP])));
    double q[4], n2 = 0;
    for (int k = 0; k < 4; k++)
        q[k] = (float)v[S_ROT + k], n2 += q[k] * q[k];
    if (!(n2 > 0))
        return e3g_fail(err, "%s: vertex %lld: rotation rot_0..3 is the zero quaternion (expected "
                             "a non-zero w x y z)", path, (long long)i);
    double n = sqrt(n2);
    for (int k = 0; k < 4; k++)
        g->rot[4 * i + k] = (float)(q[k] / n);
    for (int r = 0; r < nrest; r++)
        g->sh_rest[i * nrest + r] = (float)v[S_NEEDED + r];
    return 0;
}

/* Reads the vertex element row by row (in blocks, so memory stays near the output's size). */
static int read_vertices(ply_cursor *c, const ply_elem *e, e3g_gaussians **out, e3g_err *err)
{
    int *slot = e3g_malloc((size_t)(e->nprops + 1) * sizeof *slot);
    int nrest = 0;
    if (check_room(c, e, err) != 0 || map_vertex(c->path, e, slot, &nrest, err) != 0) {
        free(slot);
        return -1;
    }
    e3g_gaussians *g = e3g_gaussians_alloc(e->count);
    g->sh_rest_count = nrest;
    g->sh_rest = nrest ? e3g_malloc((size_t)e->count * (size_t)nrest * sizeof(float)) : NULL;
    int nslots = S_NEEDED + nrest;
    enum { BLOCK = 4096 };
    double *vals = e3g_malloc((size_t)BLOCK * (size_t)nslots * sizeof(double));
    int rc = 0;
    for (int64_t b = 0; b < e->count && rc == 0; b += BLOCK) {
        int64_t cnt = e->count - b < BLOCK ? e->count - b : BLOCK;
        rc = read_rows(c, e, b, cnt, slot, nslots, vals, err);
        for (int64_t r = 0; r < cnt && rc == 0; r++)
            rc = convert_row(c->path, b + r, vals + r * nslots, nrest, g, err);
    }
    free(vals);
    free(slot);
    if (rc != 0) {
        e3g_gaussians_free(g);
        return -1;
    }
    *out = g;
    return 0;
}

int e3g_gaussians_parse_ply(const void *buf, size_t n, const char *path, e3g_gaussians **out,
                            e3g_err *err)
{
    *out = NULL;
    ply_header h;
    if (header_parse(buf, n, path, &h, err) != 0)
        return -1;
    ply_cursor c = {.path = path, .format = h.format, .p = (const unsigned char *)buf + h.data_offset,
                    .end = (const unsigned char *)buf + n};
    for (size_t i = 0; i < h.data_offset; i++)
        c.line_no += ((const char *)buf)[i] == '\n';
    int vi = -1;
    for (int i = 0; i < h.nelems; i++)
        if (strcmp(h.elems[i].name, "vertex") == 0)
            vi = i;
    int rc = 0;
    if (vi < 0)
        rc = e3g_fail(err, "%s: PLY header declares no 'vertex' element", path);
    e3g_gaussians *g = NULL;
    for (int i = 0; i < h.nelems && rc == 0; i++)
        rc = i == vi ? read_vertices(&c, &h.elems[i], &g, err)
                     : skip_element(&c, &h.elems[i], err);
    if (rc == 0)
        rc = check_end(&c, err);
    header_free(&h);
    if (rc != 0) {
        e3g_gaussians_free(g);
        return -1;
    }
    *out = g;
    return 0;
}

int e3g_gaussians_load_ply(const char *path, e3g_gaussians **out, e3g_err *err)
{
    *out = NULL;
    char *data;
    size_t n;
    if (e3g_read_file(path, &data, &n, err) != 0)
        return -1;
    int rc = e3g_gaussians_parse_ply(data, n, path, out, err);
    free(data);
    return rc;
}

/* ---- writer --------------------------------------------------------------------------------- */

static void put_f32(unsigned char **p, double v)
{
    float f = (float)v;
    uint32_t u;
    memcpy(&u, &f, 4);
    for (int i = 0; i < 4; i++)
        *(*p)++ = (unsigned char)(u >> (8 * i));
}

static int check_gaussian(const e3g_gaussians *g, int64_t i, e3g_err *err)
{
    const char *fields[] = {"pos", "rgb", "scale"};
    const float *arr[] = {g->pos, g->rgb, g->scale};
    for (int f = 0; f < 3; f++)
        for (int k = 0; k < 3; k++)
            if (!isfinite(arr[f][3 * i + k]))
                return e3g_fail(err, "gaussian %lld: %s[%d] is not finite", (long long)i,
                                fields[f], k);
    for (int k = 0; k < 3; k++)
        if (g->scale[3 * i + k] < 0)
            return e3g_fail(err, "gaussian %lld: scale[%d] = %g, expected >= 0", (long long)i, k,
                            g->scale[3 * i + k]);
    float o = g->opacity[i];
    if (!(o >= 0 && o <= 1))
        return e3g_fail(err, "gaussian %lld: opacity %g, expected in [0, 1]", (long long)i, o);
    const float *q = g->rot + 4 * i;
    if (!(isfinite(q[0]) && isfinite(q[1]) && isfinite(q[2]) && isfinite(q[3])) ||
        (q[0] == 0 && q[1] == 0 && q[2] == 0 && q[3] == 0))
        return e3g_fail(err, "gaussian %lld: rotation is zero or not finite", (long long)i);
    for (int r = 0; r < g->sh_rest_count; r++)
        if (!isfinite(g->sh_rest[i * g->sh_rest_count + r]))
            return e3g_fail(err, "gaussian %lld: sh_rest[%d] is not finite", (long long)i, r);
    return 0;
}

static size_t write_header(const e3g_gaussians *g, char *h, size_t cap)
{
    size_t n = (size_t)snprintf(h, cap, "ply\nformat binary_little_endian 1.0\nelement vertex "
                                        "%lld\n", (long long)g->n);
    const char *head[] = {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"};
    const char *tail[] = {"opacity", "scale_0", "scale_1", "scale_2",
                          "rot_0", "rot_1", "rot_2", "rot_3"};
    for (size_t i = 0; i < E3G_ARRAY_LEN(head); i++)
        n += (size_t)snprintf(h + n, cap - n, "property float %s\n", head[i]);
    for (int r = 0; r < g->sh_rest_count; r++)
        n += (size_t)snprintf(h + n, cap - n, "property float f_rest_%d\n", r);
    for (size_t i = 0; i < E3G_ARRAY_LEN(tail); i++)
        n += (size_t)snprintf(h + n, cap - n, "property float %s\n", tail[i]);
    n += (size_t)snprintf(h + n, cap - n, "end_header\n");
    return n;
}

static void write_row(const e3g_gaussians *g, int64_t i, unsigned char **p)
{
    for (int k = 0; k < 3; k++)
        put_f32(p, g->pos[3 * i + k]);
    for (int k = 0; k < 3; k++)
        put_f32(p, 0.0);
    for (int k = 0; k < 3; k++)
        put_f32(p, e3g_rgb_to_sh0(g->rgb[3 * i + k]));
    for (int r = 0; r < g->sh_rest_count; r++)
        put_f32(p, g->sh_rest[i * g->sh_rest_count + r]);
    /* The nearest floats inside (0, 1), so 0 and 1 still have finite logits. */
    double o = fmin(fmax((double)g->opacity[i], (double)FLT_MIN), 1.0 - 0x1p-24);
    put_f32(p, log(o) - log1p(-o));
    for (int k = 0; k < 3; k++)
        put_f32(p, log(fmax((double)g->scale[3 * i + k], (double)FLT_MIN)));
    for (int k = 0; k < 4; k++)
        put_f32(p, g->rot[4 * i + k]);
}

int e3g_gaussians_serialize_ply(const e3g_gaussians *g, void **buf, size_t *n, e3g_err *err)
{
    *buf = NULL;
    *n = 0;
    if (g->sh_rest_count < 0 || (g->sh_rest_count > 0 && !g->sh_rest))
        return e3g_fail(err, "gaussians: sh_rest_count %d without sh_rest data",
                        g->sh_rest_count);
    for (int64_t i = 0; i < g->n; i++)
        if (check_gaussian(g, i, err) != 0)
            return -1;
    size_t cap_h = 512 + 32 * (size_t)g->sh_rest_count;
    size_t stride = 4 * (17 + (size_t)g->sh_rest_count);
    unsigned char *out = e3g_malloc(cap_h + (size_t)g->n * stride);
    size_t hn = write_header(g, (char *)out, cap_h);
    unsigned char *p = out + hn;
    for (int64_t i = 0; i < g->n; i++)
        write_row(g, i, &p);
    *buf = out;
    *n = (size_t)(p - out);
    return 0;
}

int e3g_gaussians_save_ply(const char *path, const e3g_gaussians *g, e3g_err *err)
{
    void *buf;
    size_t n;
    if (e3g_gaussians_serialize_ply(g, &buf, &n, err) != 0)
        return e3g_failwrap(err, "%s", path);
    int rc = e3g_write_file_atomic(path, buf, n, err);
    free(buf);
    return rc;
}
