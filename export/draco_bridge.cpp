/* draco_bridge.cpp — the Draco encoder behind draco_bridge.h: builds a draco::PointCloud or
 * draco::Mesh from plain arrays, encodes it (sequential for point clouds, edgebreaker for meshes,
 * per-attribute quantisation), then decodes the bytes again to report decoded counts, ranges and
 * (point clouds) errors. Does not know what the attributes mean; glb.c names them. */
#include "draco_bridge.h"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <memory>
#include <vector>

#include <draco/compression/decode.h>
#include <draco/compression/expert_encode.h>
#include <draco/mesh/mesh.h>
#include <draco/point_cloud/point_cloud.h>

namespace {

draco::DataType to_draco(e3g_draco_dtype t)
{
    switch (t) {
    case E3G_DRACO_U8: return draco::DT_UINT8;
    case E3G_DRACO_U16: return draco::DT_UINT16;
    default: return draco::DT_FLOAT32;
    }
}

size_t dtype_size(e3g_draco_dtype t)
{
    return t == E3G_DRACO_U8 ? 1 : t == E3G_DRACO_U16 ? 2 : 4;
}

draco::GeometryAttribute::Type to_draco(e3g_draco_kind k)
{
    switch (k) {
    case E3G_DRACO_POSITION: return draco::GeometryAttribute::POSITION;
    case E3G_DRACO_COLOR: return draco::GeometryAttribute::COLOR;
    default: return draco::GeometryAttribute::GENERIC;
    }
}

double input_value(const e3g_draco_attr &a, int64_t i)
{
    switch (a.dtype) {
    case E3G_DRACO_U8: return static_cast<const uint8_t *>(a.data)[i];
    case E3G_DRACO_U16: return static_cast<const uint16_t *>(a.data)[i];
    default: return static_cast<const float *>(a.data)[i];
    }
}

/* Adds the attributes to pc (a PointCloud or a Mesh) with identity point -> value mapping. */
int add_attributes(draco::PointCloud *pc, int64_t n, e3g_draco_attr *attrs, int nattr, e3g_err *err)
{
    for (int k = 0; k < nattr; k++) {
        e3g_draco_attr &a = attrs[k];
        if (a.ncomp < 1 || a.ncomp > 4 || !a.data)
            return e3g_fail(err, "draco: attribute %d: expected 1..4 components and data", k);
        draco::GeometryAttribute ga;
        const size_t vsize = dtype_size(a.dtype) * size_t(a.ncomp);
        ga.Init(to_draco(a.kind), nullptr, uint8_t(a.ncomp), to_draco(a.dtype), a.normalized != 0,
                int64_t(vsize), 0);
        const int id = pc->AddAttribute(ga, true, draco::AttributeValueIndex::ValueType(n));
        if (id < 0)
            return e3g_fail(err, "draco: attribute %d: AddAttribute failed", k);
        draco::PointAttribute *pa = pc->attribute(id);
        const uint8_t *src = static_cast<const uint8_t *>(a.data);
        for (int64_t i = 0; i < n; i++)
            pa->SetAttributeValue(draco::AttributeValueIndex(uint32_t(i)), src + size_t(i) * vsize);
        a.id = int(pa->unique_id());
    }
    return 0;
}

/* Decodes buf and fills counts, ranges and errors. */
int check_decoded(const draco::EncoderBuffer &eb, int64_t n, bool is_mesh, e3g_draco_attr *attrs,
                  int nattr, int64_t *decoded_points, int64_t *decoded_faces, e3g_err *err)
{
    draco::DecoderBuffer db;
    db.Init(eb.data(), eb.size());
    draco::Decoder dec;
    std::unique_ptr<draco::PointCloud> pc;
    int64_t faces = 0;
    if (is_mesh) {
        auto r = dec.DecodeMeshFromBuffer(&db);
        if (!r.ok())
            return e3g_fail(err, "draco: decoding the encoded mesh failed: %s",
                            r.status().error_msg());
        faces = int64_t(r.value()->num_faces());
        pc = std::move(r).value();
    } else {
        auto r = dec.DecodePointCloudFromBuffer(&db);
        if (!r.ok())
            return e3g_fail(err, "draco: decoding the encoded point cloud failed: %s",
                            r.status().error_msg());
        pc = std::move(r).value();
    }
    const int64_t np = int64_t(pc->num_points());
    if (!is_mesh && np != n)
        return e3g_fail(err, "draco: the decoded point cloud has %lld points, expected %lld",
                        (long long)np, (long long)n);
    for (int k = 0; k < nattr; k++) {
        e3g_draco_attr &a = attrs[k];
        const draco::PointAttribute *pa = pc->GetAttributeByUniqueId(uint32_t(a.id));
        if (!pa || pa->num_components() != a.ncomp)
            return e3g_fail(err, "draco: attribute %d (id %d) missing after decoding", k, a.id);
        for (int c = 0; c < a.ncomp; c++) {
            a.min[c] = HUGE_VAL;
            a.max[c] = -HUGE_VAL;
        }
        a.max_err = is_mesh ? -1.0 : 0.0;
        double v[4];
        for (int64_t i = 0; i < np; i++) {
            if (!pa->ConvertValue<double>(pa->mapped_index(draco::PointIndex(uint32_t(i))),
                                          int8_t(a.ncomp), v))
                return e3g_fail(err, "draco: attribute %d: cannot read decoded value %lld", k,
                                (long long)i);
            for (int c = 0; c < a.ncomp; c++) {
                if (v[c] < a.min[c]) a.min[c] = v[c];
                if (v[c] > a.max[c]) a.max[c] = v[c];
                if (!is_mesh) {
                    const double e = std::fabs(v[c] - input_value(a, i * a.ncomp + c));
                    if (e > a.max_err) a.max_err = e;
                }
            }
        }
    }
    if (decoded_points) *decoded_points = np;
    if (decoded_faces) *decoded_faces = faces;
    return 0;
}

int encode(int64_t n, const uint32_t *faces, int64_t nf, e3g_draco_attr *attrs, int nattr,
           void **buf, size_t *len, int64_t *decoded_points, int64_t *decoded_faces, e3g_err *err)
{
    if (n < 1 || n > int64_t(INT32_MAX) || nf < 0 || nf > int64_t(INT32_MAX) || nattr < 1)
        return e3g_fail(err, "draco: expected 1..2^31 points, a face count >= 0 and attributes "
                        "(got %lld points, %lld faces, %d attributes)", (long long)n,
                        (long long)nf, nattr);
    const bool is_mesh = faces != nullptr;
    std::unique_ptr<draco::PointCloud> pc;
    draco::Mesh *mesh_view = nullptr;  /* pc as a Mesh: ExpertEncoder has a constructor per type */
    if (is_mesh) {
        auto mesh = std::make_unique<draco::Mesh>();
        mesh_view = mesh.get();
        mesh->SetNumFaces(size_t(nf));
        for (int64_t f = 0; f < nf; f++) {
            draco::Mesh::Face face;
            for (int c = 0; c < 3; c++) {
                const uint32_t v = faces[f * 3 + c];
                if (int64_t(v) >= n)
                    return e3g_fail(err, "draco: face %lld names point %u of %lld", (long long)f,
                                    v, (long long)n);
                face[c] = draco::PointIndex(v);
            }
            mesh->SetFace(draco::FaceIndex(uint32_t(f)), face);
        }
        pc = std::move(mesh);
    } else {
        pc = std::make_unique<draco::PointCloud>();
    }
    pc->set_num_points(draco::PointIndex::ValueType(n));
    if (add_attributes(pc.get(), n, attrs, nattr, err) < 0)
        return -1;

    std::unique_ptr<draco::ExpertEncoder> encp =
        mesh_view ? std::make_unique<draco::ExpertEncoder>(*mesh_view)
                  : std::make_unique<draco::ExpertEncoder>(*pc);
    draco::ExpertEncoder &enc = *encp;
    for (int k = 0; k < nattr; k++) {
        if (attrs[k].dtype != E3G_DRACO_F32 || attrs[k].bits == 0)
            continue;
        if (attrs[k].bits < 1 || attrs[k].bits > 30)
            return e3g_fail(err, "draco: attribute %d: quantisation bits %d outside 1..30", k,
                            attrs[k].bits);
        enc.SetAttributeQuantization(attrs[k].id, attrs[k].bits);
    }
    enc.SetEncodingMethod(is_mesh ? int(draco::MESH_EDGEBREAKER_ENCODING)
                                  : int(draco::POINT_CLOUD_SEQUENTIAL_ENCODING));
    enc.SetSpeedOptions(0, 0);  /* best compression; encoding cost is small next to the rest */
    draco::EncoderBuffer eb;
    const draco::Status st = enc.EncodeToBuffer(&eb);
    if (!st.ok())
        return e3g_fail(err, "draco: encoding failed: %s", st.error_msg());
    if (check_decoded(eb, n, is_mesh, attrs, nattr, decoded_points, decoded_faces, err) < 0)
        return -1;
    *len = eb.size();
    *buf = e3g_malloc(eb.size() ? eb.size() : 1);
    memcpy(*buf, eb.data(), eb.size());
    return 0;
}

} // namespace

extern "C" int e3g_draco_encode(int64_t n, const uint32_t *faces, int64_t nf,
                                e3g_draco_attr *attrs, int nattr, void **buf, size_t *len,
                                int64_t *decoded_points, int64_t *decoded_faces, e3g_err *err)
{
    *buf = nullptr;
    *len = 0;
    try {
        return encode(n, faces, nf, attrs, nattr, buf, len, decoded_points, decoded_faces, err);
    } catch (const std::exception &e) {
        return e3g_fail(err, "draco: %s", e.what());
    } catch (...) {
        return e3g_fail(err, "draco: unknown exception");
    }
}
