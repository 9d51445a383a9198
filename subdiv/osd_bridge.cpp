/* osd_bridge.cpp — the one C++ file of the subdiv stage: OpenSubdiv 3.5 Far (TopologyDescriptor
 * with one face-varying channel, uniform Loop-topology refinement, PrimvarRefinerReal<double>,
 * StencilTableFactoryReal<double>) behind the extern "C" API of osd_bridge.h. Every entry point
 * catches all exceptions and turns them, and Far's own error messages, into e3g_err codes. */
#include "osd_bridge.h"

#include <far/error.h>
#include <far/primvarRefiner.h>
#include <far/stencilTableFactory.h>
#include <far/topologyDescriptor.h>

#include <algorithm>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <exception>
#include <mutex>
#include <new>
#include <string>
#include <vector>

namespace Far = OpenSubdiv::Far;
namespace Sdc = OpenSubdiv::Sdc;

static_assert(sizeof(Far::Index) == sizeof(int32_t), "Far::Index must be 32-bit");

struct e3g_osd {
    e3g_osd_scheme scheme;
    int level;
    int base_nv;
    int base_nvt;                      /* the caller's UV value count */
    std::vector<int32_t> fvar_source;  /* Far's base fvar value -> caller's UV index */
    Far::TopologyRefiner *refiner;
    Far::StencilTableReal<double> const *stencils;
    std::vector<int32_t> id_offset, id_size, id_index; /* level 0: identity stencils */
    std::vector<double> id_weight;
};

/* ---- error capture: Far prints to stdout by default; we collect its text per thread ---- */

static thread_local std::string far_messages;

static void far_error_cb(Far::ErrorType, const char *msg)
{
    if (!msg) return;
    if (!far_messages.empty()) far_messages += "; ";
    far_messages += msg;
}

static void far_warning_cb(const char *msg) { far_error_cb(Far::FAR_RUNTIME_ERROR, msg); }

static void far_capture_begin()
{
    static std::once_flag once;
    std::call_once(once, [] {
        Far::SetErrorCallback(far_error_cb);
        Far::SetWarningCallback(far_warning_cb);
    });
    far_messages.clear();
}

static int fail(e3g_err *err, int code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int fail(e3g_err *err, int code, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return code;
}

/* Called from inside catch (...): rethrows to classify the exception (a "Lippincott" function),
 * so every entry point ends with one line and no exception crosses into C. */
static int on_exception(e3g_err *err, const char *ctx)
{
    try {
        throw;
    } catch (const std::bad_alloc &) {
        return fail(err, E3G_OSD_ENOMEM, "opensubdiv: %s: out of memory", ctx);
    } catch (const std::exception &e) {
        return fail(err, E3G_OSD_EINTERNAL, "opensubdiv: %s: %s", ctx, e.what());
    } catch (...) {
        return fail(err, E3G_OSD_EINTERNAL, "opensubdiv: %s: unknown exception", ctx);
    }
}

/* ---- a runtime-width primvar for PrimvarRefiner: one row of k doubles ---- */

namespace {

struct Row {
    double *p;
    int k;
    void Clear() { std::fill(p, p + k, 0.0); }
    void AddWithWeight(Row const &src, double w) {
        for (int i = 0; i < k; i++) p[i] += w * src.p[i];
    }
};

/* Indexing yields a Row by value; the const_cast lets source views (read only by Far) share the
 * type with destination views. */
struct View {
    const double *base;
    int k;
    Row operator[](int i) const { return Row{const_cast<double *>(base) + (size_t)i * k, k}; }
};

} // namespace

extern "C" int e3g_osd_scheme_parse(const char *name, e3g_osd_scheme *out)
{
    if (name && strcmp(name, "linear") == 0) { *out = E3G_OSD_LINEAR; return 0; }
    if (name && strcmp(name, "loop") == 0) { *out = E3G_OSD_LOOP; return 0; }
    return -1;
}

extern "C" const char *e3g_osd_scheme_name(e3g_osd_scheme s)
{
    return s == E3G_OSD_LOOP ? "loop" : "linear";
}

/* ---- creation ---- */

static int check_faces(int nv, int nf, const int32_t *faces, int nvt, const int32_t *ft,
                       int level, e3g_err *err)
{
    if (nv < 3 || nf < 1 || nvt < 1 || !faces || !ft)
        return fail(err, E3G_OSD_EINVAL,
                    "opensubdiv: expected at least 3 vertices, 1 face and 1 UV value, got "
                    "%d vertices, %d faces, %d UV values", nv, nf, nvt);
    if (level < 0 || level > E3G_OSD_MAX_LEVEL)
        return fail(err, E3G_OSD_EINVAL, "opensubdiv: level %d: expected 0..%d", level,
                    E3G_OSD_MAX_LEVEL);
    if ((int64_t)nf * 3 * ((int64_t)1 << (2 * level)) > INT32_MAX)
        return fail(err, E3G_OSD_EINVAL,
                    "opensubdiv: %d faces at level %d exceed 32-bit indices", nf, level);
    for (int f = 0; f < nf; f++) {
        const int32_t *v = faces + 3 * f, *t = ft + 3 * f;
        for (int c = 0; c < 3; c++) {
            if (v[c] < 0 || v[c] >= nv)
                return fail(err, E3G_OSD_EINVAL,
                            "opensubdiv: face %d: vertex index %d: expected 0..%d", f, v[c],
                            nv - 1);
            if (t[c] < 0 || t[c] >= nvt)
                return fail(err, E3G_OSD_EINVAL,
                            "opensubdiv: face %d: UV index %d: expected 0..%d", f, t[c], nvt - 1);
        }
        if (v[0] == v[1] || v[1] == v[2] || v[0] == v[2])
            return fail(err, E3G_OSD_EINVAL,
                        "opensubdiv: face %d (%d %d %d) is degenerate: a vertex repeats", f, v[0],
                        v[1], v[2]);
    }
    return 0;
}

/* Far wants every face-varying value to belong to one vertex. Meshes in the wild sometimes share
 * a UV index between different vertices (or leave UV values unused), so each (vertex, UV index)
 * pair used by a face becomes one Far value, and fvar_source maps it back. */
static void build_fvar_values(int nf, const int32_t *faces, const int32_t *ft,
                              std::vector<int32_t> &values, std::vector<int32_t> &source)
{
    std::vector<int64_t> keys((size_t)nf * 3);
    for (size_t i = 0; i < keys.size(); i++)
        keys[i] = ((int64_t)ft[i] << 32) | (uint32_t)faces[i];
    std::vector<int64_t> uniq(keys);
    std::sort(uniq.begin(), uniq.end());
    uniq.erase(std::unique(uniq.begin(), uniq.end()), uniq.end());
    source.resize(uniq.size());
    for (size_t i = 0; i < uniq.size(); i++) source[i] = (int32_t)(uniq[i] >> 32);
    values.resize(keys.size());
    for (size_t i = 0; i < keys.size(); i++)
        values[i] = (int32_t)(std::lower_bound(uniq.begin(), uniq.end(), keys[i]) - uniq.begin());
}

static Far::TopologyRefiner *make_refiner(int nv, int nf, const int32_t *faces,
                                          const std::vector<int32_t> &fvals, int nvals,
                                          e3g_osd_scheme scheme)
{
    Sdc::Options so;
    so.SetVtxBoundaryInterpolation(Sdc::Options::VTX_BOUNDARY_EDGE_ONLY);
    so.SetFVarLinearInterpolation(scheme == E3G_OSD_LINEAR ? Sdc::Options::FVAR_LINEAR_ALL
                                                           : Sdc::Options::FVAR_LINEAR_BOUNDARIES);
    std::vector<int> verts_per_face((size_t)nf, 3);
    Far::TopologyDescriptor::FVarChannel uv;
    uv.numValues = nvals;
    uv.valueIndices = fvals.data();
    Far::TopologyDescriptor desc;
    desc.numVertices = nv;
    desc.numFaces = nf;
    desc.numVertsPerFace = verts_per_face.data();
    desc.vertIndicesPerFace = faces;
    desc.numFVarChannels = 1;
    desc.fvarChannels = &uv;
    typedef Far::TopologyRefinerFactory<Far::TopologyDescriptor> Factory;
    return Factory::Create(desc, Factory::Options(Sdc::SCHEME_LOOP, so));
}

extern "C" int e3g_osd_create(int nv, int nf, const int32_t *faces, int nvt, const int32_t *ft,
                              e3g_osd_scheme scheme, int level, e3g_osd **out, e3g_err *err)
{
    *out = nullptr;
    int rc = check_faces(nv, nf, faces, nvt, ft, level, err);
    if (rc) return rc;
    e3g_osd *h = nullptr;
    try {
        far_capture_begin();
        h = new e3g_osd();
        h->scheme = scheme;
        h->level = level;
        h->base_nv = nv;
        h->base_nvt = nvt;
        h->refiner = nullptr;
        h->stencils = nullptr;
        std::vector<int32_t> fvals;
        build_fvar_values(nf, faces, ft, fvals, h->fvar_source);
        h->refiner = make_refiner(nv, nf, faces, fvals, (int)h->fvar_source.size(), scheme);
        if (!h->refiner) {
            rc = fail(err, E3G_OSD_ETOPOLOGY, "opensubdiv: invalid topology: %s",
                      far_messages.empty() ? "rejected by Far" : far_messages.c_str());
            delete h;
            return rc;
        }
        if (level > 0) {
            Far::TopologyRefiner::UniformOptions uo(level);
            uo.fullTopologyInLastLevel = true;
            h->refiner->RefineUniform(uo);
        }
        int expect = nf << (2 * level);
        if (h->refiner->GetLevel(level).GetNumFaces() != expect) {
            rc = fail(err, E3G_OSD_ETOPOLOGY,
                      "opensubdiv: level %d has %d faces, expected %d (faces dropped as holes)%s%s",
                      level, h->refiner->GetLevel(level).GetNumFaces(), expect,
                      far_messages.empty() ? "" : ": ", far_messages.c_str());
            e3g_osd_free(h);
            return rc;
        }
        *out = h;
        return 0;
    } catch (...) {
        e3g_osd_free(h);
        return on_exception(err, "create");
    }
}

extern "C" void e3g_osd_free(e3g_osd *h)
{
    if (!h) return;
    delete h->stencils;
    delete h->refiner;
    delete h;
}

/* ---- queries ---- */

extern "C" int e3g_osd_level(const e3g_osd *h) { return h->level; }
extern "C" e3g_osd_scheme e3g_osd_get_scheme(const e3g_osd *h) { return h->scheme; }
extern "C" int e3g_osd_base_vertices(const e3g_osd *h) { return h->base_nv; }
extern "C" int e3g_osd_base_fvar_values(const e3g_osd *h) { return h->base_nvt; }

extern "C" int e3g_osd_num_vertices(const e3g_osd *h)
{
    return h->refiner->GetLevel(h->level).GetNumVertices();
}
extern "C" int e3g_osd_num_faces(const e3g_osd *h)
{
    return h->refiner->GetLevel(h->level).GetNumFaces();
}
extern "C" int e3g_osd_num_fvar_values(const e3g_osd *h)
{
    return h->refiner->GetLevel(h->level).GetNumFVarValues(0);
}

extern "C" int e3g_osd_faces(const e3g_osd *h, int32_t *faces, e3g_err *err)
{
    try {
        Far::TopologyLevel const &lv = h->refiner->GetLevel(h->level);
        for (int f = 0; f < lv.GetNumFaces(); f++) {
            Far::ConstIndexArray fv = lv.GetFaceVertices(f);
            if (fv.size() != 3)
                return fail(err, E3G_OSD_EINTERNAL, "opensubdiv: face %d has %d vertices", f,
                            fv.size());
            for (int c = 0; c < 3; c++) faces[3 * f + c] = fv[c];
        }
        return 0;
    } catch (...) {
        return on_exception(err, "faces");
    }
}

extern "C" int e3g_osd_fvar_faces(const e3g_osd *h, int32_t *ft, e3g_err *err)
{
    try {
        Far::TopologyLevel const &lv = h->refiner->GetLevel(h->level);
        for (int f = 0; f < lv.GetNumFaces(); f++) {
            Far::ConstIndexArray fv = lv.GetFaceFVarValues(f, 0);
            if (fv.size() != 3)
                return fail(err, E3G_OSD_EINTERNAL, "opensubdiv: face %d has %d UV values", f,
                            fv.size());
            for (int c = 0; c < 3; c++) ft[3 * f + c] = fv[c];
        }
        return 0;
    } catch (...) {
        return on_exception(err, "UV faces");
    }
}

/* ---- primvar refinement, level by level ---- */

/* Runs levels 1..L, ping-ponging through two scratch buffers sized for the largest intermediate
 * level; the last level is written straight into dst. count(l) is the element count of level l,
 * step(l, src, dst) interpolates level l from level l-1. */
template <class Count, class Step>
static void refine_levels(int L, int k, const double *src, double *dst, Count count, Step step)
{
    size_t most = 0;
    for (int l = 1; l < L; l++) most = std::max(most, (size_t)count(l));
    std::vector<double> a(most * (size_t)k), b(most * (size_t)k);
    const double *from = src;
    for (int l = 1; l <= L; l++) {
        double *to = (l == L) ? dst : (l % 2 ? a.data() : b.data());
        step(l, View{from, k}, View{to, k});
        from = to;
    }
}

extern "C" int e3g_osd_refine_vertex(const e3g_osd *h, const double *src, int k, double *dst,
                                     e3g_err *err)
{
    if (k < 1) return fail(err, E3G_OSD_EINVAL, "opensubdiv: primvar width %d: expected >= 1", k);
    try {
        if (h->level == 0) {
            memcpy(dst, src, sizeof(double) * (size_t)h->base_nv * k);
            return 0;
        }
        Far::PrimvarRefinerReal<double> pr(*h->refiner);
        auto count = [&](int l) { return h->refiner->GetLevel(l).GetNumVertices(); };
        auto step = [&](int l, View s, View d) {
            if (h->scheme == E3G_OSD_LINEAR)
                pr.InterpolateVarying(l, s, d);
            else
                pr.Interpolate(l, s, d);
        };
        refine_levels(h->level, k, src, dst, count, step);
        return 0;
    } catch (...) {
        return on_exception(err, "vertex primvar refinement");
    }
}

extern "C" int e3g_osd_refine_fvar(const e3g_osd *h, const double *src, int k, double *dst,
                                   e3g_err *err)
{
    if (k < 1) return fail(err, E3G_OSD_EINVAL, "opensubdiv: primvar width %d: expected >= 1", k);
    try {
        /* Far's base values are (vertex, UV) pairs: expand the caller's UVs to them first. */
        size_t n0 = h->fvar_source.size();
        std::vector<double> base(n0 * (size_t)k);
        for (size_t i = 0; i < n0; i++)
            memcpy(&base[i * k], src + (size_t)h->fvar_source[i] * k, sizeof(double) * k);
        if (h->level == 0) {
            memcpy(dst, base.data(), sizeof(double) * base.size());
            return 0;
        }
        Far::PrimvarRefinerReal<double> pr(*h->refiner);
        auto count = [&](int l) { return h->refiner->GetLevel(l).GetNumFVarValues(0); };
        auto step = [&](int l, View s, View d) { pr.InterpolateFaceVarying(l, s, d, 0); };
        refine_levels(h->level, k, base.data(), dst, count, step);
        return 0;
    } catch (...) {
        return on_exception(err, "face-varying refinement");
    }
}

/* ---- stencils ---- */

static void identity_stencils(e3g_osd *h)
{
    int n = h->base_nv;
    h->id_offset.resize(n);
    h->id_size.assign(n, 1);
    h->id_index.resize(n);
    h->id_weight.assign(n, 1.0);
    for (int i = 0; i < n; i++) h->id_offset[i] = h->id_index[i] = i;
}

static void fill_stencils(const e3g_osd *h, e3g_osd_stencils *out)
{
    if (h->level == 0) {
        out->count = h->base_nv;
        out->offset = h->id_offset.data();
        out->size = h->id_size.data();
        out->index = h->id_index.data();
        out->weight = h->id_weight.data();
        return;
    }
    out->count = h->stencils->GetNumStencils();
    out->offset = h->stencils->GetOffsets().data();
    out->size = h->stencils->GetSizes().data();
    out->index = h->stencils->GetControlIndices().data();
    out->weight = h->stencils->GetWeights().data();
}

extern "C" int e3g_osd_get_stencils(e3g_osd *h, e3g_osd_stencils *out, e3g_err *err)
{
    try {
        if (h->level == 0 && h->id_offset.empty()) identity_stencils(h);
        if (h->level > 0 && !h->stencils) {
            typedef Far::StencilTableFactoryReal<double> Factory;
            Factory::Options o;
            o.interpolationMode = h->scheme == E3G_OSD_LINEAR ? Factory::INTERPOLATE_VARYING
                                                               : Factory::INTERPOLATE_VERTEX;
            o.generateOffsets = true;
            o.generateControlVerts = false;
            o.generateIntermediateLevels = false;
            o.factorizeIntermediateLevels = true;
            o.maxLevel = (unsigned)h->level;
            h->stencils = Factory::Create(*h->refiner, o);
            if (!h->stencils || h->stencils->GetNumStencils() != e3g_osd_num_vertices(h)) {
                int got = h->stencils ? h->stencils->GetNumStencils() : -1;
                delete h->stencils;
                h->stencils = nullptr;
                return fail(err, E3G_OSD_EINTERNAL,
                            "opensubdiv: stencil table has %d stencils, expected %d", got,
                            e3g_osd_num_vertices(h));
            }
        }
        fill_stencils(h, out);
        return 0;
    } catch (...) {
        return on_exception(err, "stencil table");
    }
}
