/* draco_decode_bridge.cpp — draco_decode_bridge.h: a Draco point cloud decoded once, its
 * attributes read out as floats by unique id. Used by the benchmark only; the writer's bridge
 * (export/draco_bridge.cpp) encodes. */
#include "draco_decode_bridge.h"

#include <exception>
#include <memory>

#include <draco/compression/decode.h>
#include <draco/point_cloud/point_cloud.h>

struct bench_draco {
    std::unique_ptr<draco::PointCloud> pc;
};

bench_draco *bench_draco_decode(const void *buf, size_t len, e3g_err *err)
{
    try {
        draco::DecoderBuffer db;
        db.Init(static_cast<const char *>(buf), len);
        draco::Decoder dec;
        auto r = dec.DecodePointCloudFromBuffer(&db);
        if (!r.ok()) {
            e3g_fail(err, "draco: decoding %zu bytes: %s", len, r.status().error_msg());
            return nullptr;
        }
        bench_draco *d = new bench_draco;
        d->pc = std::move(r).value();
        return d;
    } catch (const std::exception &e) {
        e3g_fail(err, "draco: %s", e.what());
        return nullptr;
    }
}

void bench_draco_free(bench_draco *d)
{
    delete d;
}

int64_t bench_draco_points(const bench_draco *d)
{
    return d->pc->num_points();
}

int bench_draco_floats(const bench_draco *d, int unique_id, int ncomp, float *out, e3g_err *err)
{
    const draco::PointAttribute *pa = d->pc->GetAttributeByUniqueId((uint32_t)unique_id);
    if (!pa)
        return e3g_fail(err, "draco: no attribute with unique id %d", unique_id);
    if (pa->num_components() != ncomp)
        return e3g_fail(err, "draco: attribute %d has %d components, expected %d", unique_id,
                        (int)pa->num_components(), ncomp);
    const uint32_t n = d->pc->num_points();
    for (uint32_t i = 0; i < n; i++)
        if (!pa->ConvertValue<float>(pa->mapped_index(draco::PointIndex(i)), (int8_t)ncomp,
                                     out + (size_t)i * ncomp))
            return e3g_fail(err, "draco: attribute %d: point %u cannot be read as float",
                            unique_id, i);
    return 0;
}
