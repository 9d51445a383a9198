/* mesh.c — e3g_mesh: alloc/free, and OBJ load/save through OpenMesh (core/mesh/openmesh_bridge.cpp).
 * Loading first checks the OBJ text here, line by line (numbers, index ranges, face sizes), so an
 * error names file:line — OpenMesh's reader reports no line numbers — and fan-triangulates polygons
 * into a clean triangle-only text that OpenMesh then parses. The .mtl's map_Kd gives the texture.
 * Positions and UVs pass through OpenMesh's float32 OBJ writer/reader: files hold float precision. */
#include "mesh.h"

#include "fsutil.h"
#include "openmesh_bridge.h"

#include <ctype.h>
#include <stdarg.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

e3g_mesh *e3g_mesh_alloc(int nv, int nf, int nuv)
{
    e3g_mesh *m = e3g_calloc(1, sizeof *m);
    m->nv = nv, m->nf = nf, m->nuv = nuv;
    m->verts = e3g_calloc((size_t)(nv > 0 ? nv : 1) * 3, sizeof(double));
    m->faces = e3g_calloc((size_t)(nf > 0 ? nf : 1) * 3, sizeof(int32_t));
    if (nuv > 0) {
        m->uv = e3g_calloc((size_t)nuv * 2, sizeof(double));
        m->uv_faces = e3g_calloc((size_t)(nf > 0 ? nf : 1) * 3, sizeof(int32_t));
    }
    return m;
}

void e3g_mesh_free(e3g_mesh *m)
{
    if (!m)
        return;
    free(m->verts);
    free(m->faces);
    free(m->uv);
    free(m->uv_faces);
    free(m);
}

/* ---- a growing text buffer for the canonical OBJ handed to OpenMesh ---- */

typedef struct tbuf {
    char *s;
    size_t n, cap;
} tbuf;

static void tbuf_printf(tbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void tbuf_printf(tbuf *b, const char *fmt, ...)
{
    for (;;) {
        va_list ap;
        va_start(ap, fmt);
        size_t room = b->cap - b->n;
        int k = vsnprintf(b->s ? b->s + b->n : NULL, b->s ? room : 0, fmt, ap);
        va_end(ap);
        if (k >= 0 && b->s && (size_t)k < room) {
            b->n += (size_t)k;
            return;
        }
        b->cap = b->cap ? 2 * b->cap : 1 << 16;
        if (k > 0 && b->cap < b->n + (size_t)k + 1)
            b->cap = b->n + (size_t)k + 1;
        b->s = e3g_realloc(b->s, b->cap);
    }
}

/* ---- the line checker ---- */

typedef struct obj_scan {
    const char *path;
    int line;
    long nv, nvt;           /* counts so far (pass 2): negative indices are relative to these */
    long nv_total, nvt_total; /* counts in the file (pass 1): positive indices may point ahead */
    int faces_with_uv, faces_without_uv;
    long skipped_degenerate;
    char mtllib[1024];
    tbuf verts, uvs, faces; /* canonical text, pass 2 */
} obj_scan;

/* Next whitespace-separated token of *p (within the line), or NULL. */
static const char *next_token(const char **p, size_t *len)
{
    const char *s = *p;
    while (*s == ' ' || *s == '\t')
        s++;
    if (*s == '\0')
        return NULL;
    const char *e = s;
    while (*e && *e != ' ' && *e != '\t')
        e++;
    *p = e;
    *len = (size_t)(e - s);
    return s;
}

static void tbuf_append(tbuf *b, const char *s, size_t n)
{
    if (b->n + n + 1 > b->cap) {
        b->cap = b->cap ? 2 * b->cap : 1 << 16;
        if (b->cap < b->n + n + 1)
            b->cap = b->n + n + 1;
        b->s = e3g_realloc(b->s, b->cap);
    }
    memcpy(b->s + b->n, s, n);
    b->n += n;
    b->s[b->n] = '\0';
}

/* Plain decimal notation only (what OpenMesh's reader parses): no hex floats, inf or nan. */
static int plain_number(const char *s, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!strchr("0123456789+-.eE", s[i]))
            return 0;
    return 1;
}

/* Checks `need` numbers at the start of rest; *span_end is where the last one ends, so the
 * checked text can be handed on verbatim (reprinting is the slow part of big files). */
static int parse_coords(obj_scan *o, const char *rest, int need, double *out, const char *what,
                        const char **span_end, e3g_err *err)
{
    const char *p = rest;
    for (int k = 0; k < need; k++) {
        size_t len;
        const char *t = next_token(&p, &len);
        if (!t)
            return e3g_fail(err, "%s:%d: %s: expected %d numbers, found %d", o->path, o->line,
                            what, need, k);
        char buf[64];
        if (len >= sizeof buf)
            return e3g_fail(err, "%s:%d: %s: coordinate %d is not a number", o->path, o->line,
                            what, k + 1);
        memcpy(buf, t, len);
        buf[len] = '\0';
        char *end;
        errno = 0;
        out[k] = strtod(buf, &end);
        if (end == buf || *end != '\0' || !isfinite(out[k]) || !plain_number(buf, len))
            return e3g_fail(err, "%s:%d: %s: coordinate %d ('%s') is not a finite number",
                            o->path, o->line, what, k + 1, buf);
    }
    *span_end = p;
    return 0;
}

/* One OBJ index (1-based, or negative = relative to the count so far) -> 0-based. */
static int resolve_index(obj_scan *o, const char *s, size_t len, long so_far, long total,
                         const char *what, long *out, e3g_err *err)
{
    char buf[32];
    if (len == 0 || len >= sizeof buf)
        return e3g_fail(err, "%s:%d: face: missing or overlong %s index", o->path, o->line, what);
    memcpy(buf, s, len);
    buf[len] = '\0';
    char *end;
    errno = 0;
    long i = strtol(buf, &end, 10);
    if (*end != '\0' || errno)
        return e3g_fail(err, "%s:%d: face: %s index '%s' is not an integer", o->path, o->line,
                        what, buf);
    long z = i > 0 ? i - 1 : so_far + i;
    long count = i > 0 ? total : so_far;
    if (i == 0 || z < 0 || z >= count)
        return e3g_fail(err, "%s:%d: face: %s index %ld out of range (%ld defined%s)", o->path,
                        o->line, what, i, count, i > 0 ? " in the file" : " before this line");
    *out = z;
    return 0;
}

/* "v", "v/t", "v/t/n", "v//n" -> vertex and texture-coordinate indices (t = -1 if none). */
static int parse_corner(obj_scan *o, const char *t, size_t len, long *vi, long *ti, e3g_err *err)
{
    const char *slash = memchr(t, '/', len);
    size_t vlen = slash ? (size_t)(slash - t) : len;
    if (resolve_index(o, t, vlen, o->nv, o->nv_total, "vertex", vi, err) != 0)
        return -1;
    *ti = -1;
    if (!slash)
        return 0;
    const char *u = slash + 1;
    size_t rest = len - vlen - 1;
    const char *slash2 = memchr(u, '/', rest);
    size_t ulen = slash2 ? (size_t)(slash2 - u) : rest;
    if (ulen == 0)
        return 0;
    return resolve_index(o, u, ulen, o->nvt, o->nvt_total, "texture coordinate", ti, err);
}

#define MAX_POLY 256

static void emit_triangle(obj_scan *o, const long *v, const long *t, int a, int b, int c)
{
    if (v[a] == v[b] || v[b] == v[c] || v[a] == v[c]) {
        o->skipped_degenerate++;
        return;
    }
    if (t[0] >= 0)
        tbuf_printf(&o->faces, "f %ld/%ld %ld/%ld %ld/%ld\n", v[a] + 1, t[a] + 1, v[b] + 1,
                    t[b] + 1, v[c] + 1, t[c] + 1);
    else
        tbuf_printf(&o->faces, "f %ld %ld %ld\n", v[a] + 1, v[b] + 1, v[c] + 1);
}

static int parse_face(obj_scan *o, const char *rest, e3g_err *err)
{
    long v[MAX_POLY], t[MAX_POLY];
    int n = 0;
    const char *p = rest, *tok;
    size_t len;
    while ((tok = next_token(&p, &len)) != NULL) {
        if (n == MAX_POLY)
            return e3g_fail(err, "%s:%d: face: more than %d corners", o->path, o->line, MAX_POLY);
        if (parse_corner(o, tok, len, &v[n], &t[n], err) != 0)
            return -1;
        if (n > 0 && (t[n] >= 0) != (t[0] >= 0))
            return e3g_fail(err, "%s:%d: face: some corners have texture coordinates and some "
                            "do not", o->path, o->line);
        n++;
    }
    if (n < 3)
        return e3g_fail(err, "%s:%d: face: expected at least 3 corners, found %d", o->path,
                        o->line, n);
    if (t[0] >= 0)
        o->faces_with_uv++;
    else
        o->faces_without_uv++;
    for (int k = 1; k + 1 < n; k++) /* fan: polygons in OBJ are planar and convex by spec */
        emit_triangle(o, v, t, 0, k, k + 1);
    return 0;
}

static void take_mtllib(obj_scan *o, const char *rest)
{
    while (*rest == ' ' || *rest == '\t')
        rest++;
    size_t n = strlen(rest);
    while (n && (rest[n - 1] == ' ' || rest[n - 1] == '\t'))
        n--;
    if (!o->mtllib[0] && n < sizeof o->mtllib) {
        memcpy(o->mtllib, rest, n);
        o->mtllib[n] = '\0';
    }
}

/* One line (NUL-terminated, no newline). pass 1 only counts; pass 2 checks and emits. */
static int scan_line(obj_scan *o, char *line, int pass, e3g_err *err)
{
    const char *p = line;
    size_t len;
    const char *kw = next_token(&p, &len);
    if (!kw || kw[0] == '#')
        return 0;
    int is_v = len == 1 && kw[0] == 'v', is_vt = len == 2 && memcmp(kw, "vt", 2) == 0;
    int is_f = len == 1 && kw[0] == 'f';
    if (pass == 1) {
        o->nv_total += is_v;
        o->nvt_total += is_vt;
        return 0;
    }
    double c[3];
    const char *end = p;
    if (is_v) {
        if (parse_coords(o, p, 3, c, "vertex", &end, err) != 0)
            return -1;
        tbuf_append(&o->verts, "v", 1);
        tbuf_append(&o->verts, p, (size_t)(end - p));
        tbuf_append(&o->verts, "\n", 1);
        o->nv++;
    } else if (is_vt) {
        if (parse_coords(o, p, 2, c, "texture coordinate", &end, err) != 0)
            return -1;
        tbuf_append(&o->uvs, "vt", 2);
        tbuf_append(&o->uvs, p, (size_t)(end - p));
        tbuf_append(&o->uvs, "\n", 1);
        o->nvt++;
    } else if (is_f) {
        return parse_face(o, p, err);
    } else if (len == 6 && memcmp(kw, "mtllib", 6) == 0) {
        take_mtllib(o, p);
    }
    return 0; /* vn, o, g, s, usemtl, l, p, ...: not needed */
}

static int scan_text(obj_scan *o, char *text, size_t n, int pass, e3g_err *err)
{
    o->line = 0;
    size_t i = 0;
    while (i < n) {
        size_t j = i;
        while (j < n && text[j] != '\n')
            j++;
        if (memchr(text + i, '\0', j - i) != NULL)
            return e3g_fail(err, "%s:%d: NUL byte: expected a text file", o->path, o->line + 1);
        char saved = j < n ? text[j] : '\0';
        int cr = j > i && text[j - 1] == '\r';
        if (j < n)
            text[j] = '\0';
        if (cr)
            text[j - 1] = '\0';
        o->line++;
        int rc = scan_line(o, text + i, pass, err);
        if (j < n) /* the text is scanned twice: put the line ends back */
            text[j] = saved;
        if (cr)
            text[j - 1] = '\r';
        if (rc != 0)
            return -1;
        i = j + 1;
    }
    return 0;
}

static void scan_free(obj_scan *o)
{
    free(o->verts.s);
    free(o->uvs.s);
    free(o->faces.s);
}

/* ---- materials ---- */

static void dir_of(const char *path, char *dir, size_t cap)
{
    const char *slash = strrchr(path, '/');
    if (!slash)
        snprintf(dir, cap, ".");
    else
        snprintf(dir, cap, "%.*s", (int)(slash - path), path);
}

/* 0, or -1 when the joined path does not fit. */
static int join_path(const char *dir, const char *name, char *out, size_t cap)
{
    int k = name[0] == '/' ? snprintf(out, cap, "%s", name)
                           : snprintf(out, cap, "%s/%s", dir, name);
    return k < 0 || (size_t)k >= cap ? -1 : 0;
}

/* First map_Kd of the .mtl, resolved relative to the .mtl's folder. A missing .mtl leaves the
 * texture empty (callers may look for a conventional texture name); a map_Kd naming a file that
 * does not exist is an error naming both. */
static int read_mtl_texture(const char *obj_path, const char *mtllib, char *texture, size_t cap,
                            e3g_err *err)
{
    char dir[4096], mtl[4096 + 1024];
    texture[0] = '\0';
    if (!mtllib[0])
        return 0;
    dir_of(obj_path, dir, sizeof dir);
    if (join_path(dir, mtllib, mtl, sizeof mtl) != 0)
        return e3g_fail(err, "%s: mtllib '%s': path too long", obj_path, mtllib);
    if (!e3g_file_exists(mtl))
        return 0;
    char *text;
    size_t n;
    if (e3g_read_file(mtl, &text, &n, err) != 0)
        return -1;
    int line = 0, rc = 0;
    for (char *s = text, *e; s && *s && !texture[0]; s = e ? e + 1 : NULL) {
        e = strchr(s, '\n');
        if (e)
            *e = '\0';
        line++;
        while (*s == ' ' || *s == '\t')
            s++;
        if (strncmp(s, "map_Kd", 6) != 0 || !isspace((unsigned char)s[6]))
            continue;
        char *name = s + 6;
        while (*name == ' ' || *name == '\t')
            name++;
        size_t k = strlen(name);
        while (k && isspace((unsigned char)name[k - 1]))
            name[--k] = '\0';
        char mdir[4096];
        dir_of(mtl, mdir, sizeof mdir);
        if (join_path(mdir, name, texture, cap) != 0)
            rc = e3g_fail(err, "%s:%d: map_Kd: path too long", mtl, line);
        else if (!e3g_file_exists(texture))
            rc = e3g_fail(err, "%s:%d: map_Kd: texture '%s' does not exist", mtl, line, texture);
    }
    free(text);
    return rc;
}

/* ---- load ---- */

static int check_and_canonicalise(const char *path, char *text, size_t n, obj_scan *o,
                                  e3g_err *err)
{
    memset(o, 0, sizeof *o);
    o->path = path;
    if (scan_text(o, text, n, 1, err) != 0 || scan_text(o, text, n, 2, err) != 0)
        return -1;
    if (o->faces_with_uv && o->faces_without_uv)
        return e3g_fail(err, "%s: %d faces have texture coordinates and %d do not; expected all "
                        "or none", path, o->faces_with_uv, o->faces_without_uv);
    if (o->nv == 0 || o->faces.n == 0)
        return e3g_fail(err, "%s: no %s: expected a triangle or polygon mesh", path,
                        o->nv == 0 ? "vertices" : "faces");
    return 0;
}

static e3g_mesh *mesh_from_tri(e3g_om_tri *t)
{
    e3g_mesh *m = e3g_calloc(1, sizeof *m);
    m->nv = t->nv, m->nf = t->nf, m->nuv = t->nuv;
    m->verts = t->verts;
    m->faces = t->faces;
    m->uv = t->uv;
    m->uv_faces = t->uv_faces;
    memset(t, 0, sizeof *t);
    return m;
}

int e3g_mesh_load(const char *path, e3g_mesh **out, e3g_err *err)
{
    *out = NULL;
    char *text;
    size_t n;
    if (e3g_read_file(path, &text, &n, err) != 0)
        return -1;
    obj_scan o;
    int rc = check_and_canonicalise(path, text, n, &o, err);
    free(text);
    if (rc != 0) {
        scan_free(&o);
        return -1;
    }
    tbuf all = {0};
    tbuf_printf(&all, "%s%s%s", o.verts.s ? o.verts.s : "", o.uvs.s ? o.uvs.s : "", o.faces.s);
    e3g_om_tri t;
    char msg[512];
    int with_uv = o.faces_with_uv > 0;
    rc = e3g_om_read_obj_text(all.s, all.n, with_uv, &t, msg, sizeof msg);
    free(all.s);
    if (rc != 0) {
        scan_free(&o);
        return e3g_fail(err, "%s: %s", path, msg);
    }
    e3g_mesh *m = mesh_from_tri(&t);
    rc = read_mtl_texture(path, o.mtllib, m->texture, sizeof m->texture, err);
    scan_free(&o);
    if (rc != 0) {
        e3g_mesh_free(m);
        return -1;
    }
    *out = m;
    return 0;
}

/* ---- save ---- */

static int check_for_save(const char *path, const e3g_mesh *m, e3g_err *err)
{
    if (m->nv <= 0 || m->nf <= 0)
        return e3g_fail(err, "%s: mesh to write has %d vertices and %d faces: expected both > 0",
                        path, m->nv, m->nf);
    for (size_t i = 0; i < (size_t)m->nv * 3; i++)
        if (!isfinite(m->verts[i]))
            return e3g_fail(err, "%s: vertex %zu is not finite", path, i / 3);
    for (size_t i = 0; i < (size_t)m->nf * 3; i++) {
        if (m->faces[i] < 0 || m->faces[i] >= m->nv)
            return e3g_fail(err, "%s: face %zu: vertex index %d out of range [0, %d)", path,
                            i / 3, m->faces[i], m->nv);
        if (m->uv_faces && (m->uv_faces[i] < 0 || m->uv_faces[i] >= m->nuv))
            return e3g_fail(err, "%s: face %zu: uv index %d out of range [0, %d)", path, i / 3,
                            m->uv_faces[i], m->nuv);
    }
    return 0;
}

/* "dir/mesh.obj" -> "dir/mesh.mtl" and its base name "mesh.mtl". */
static void mtl_paths(const char *path, char *mtl, size_t cap, const char **base)
{
    const char *dot = strrchr(path, '.'), *slash = strrchr(path, '/');
    int stem = dot && (!slash || dot > slash) ? (int)(dot - path) : (int)strlen(path);
    snprintf(mtl, cap, "%.*s.mtl", stem, path);
    const char *s = strrchr(mtl, '/');
    *base = s ? s + 1 : mtl;
}

int e3g_mesh_save(const char *path, const e3g_mesh *m, const char *texture_name, e3g_err *err)
{
    if (check_for_save(path, m, err) != 0)
        return -1;
    e3g_om_tri t = {m->nv, m->nf, m->nuv, m->verts, m->faces, m->uv, m->uv_faces};
    char *body, msg[512];
    size_t n;
    /* 9 significant digits: exact for the float32 values OpenMesh's OBJ writer passes on. */
    if (e3g_om_write_obj_text(&t, 9, &body, &n, msg, sizeof msg) != 0)
        return e3g_fail(err, "%s: %s", path, msg);
    char mtl[4096 + 8];
    const char *mtl_base;
    mtl_paths(path, mtl, sizeof mtl, &mtl_base);
    tbuf all = {0};
    if (texture_name)
        tbuf_printf(&all, "mtllib %s\nusemtl material0\n", mtl_base);
    tbuf_printf(&all, "%s", body);
    free(body);
    int rc = 0;
    if (texture_name) {
        tbuf mt = {0};
        tbuf_printf(&mt, "newmtl material0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd %s\n",
                    texture_name);
        rc = e3g_write_file_atomic(mtl, mt.s, mt.n, err);
        free(mt.s);
    }
    if (rc == 0)
        rc = e3g_write_file_atomic(path, all.s, all.n, err);
    free(all.s);
    return rc;
}
