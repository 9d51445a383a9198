// openmesh_bridge.cpp — OBJ text <-> plain triangle arrays through OpenMesh 9, behind the extern "C"
// header openmesh_bridge.h. Per-corner UVs ride on halfedge texcoords (Options::FaceTexCoord).
// Does not touch files, materials or textures (core/mesh/mesh.c does), and never throws across the
// bridge: OpenMesh's own messages are silenced and failures come back as text.
#include "openmesh_bridge.h"

// OpenMesh's VectorT default constructor leaves its elements unset on purpose (speed); GCC 12
// then warns inside OpenMesh's property containers for every instantiation. Not our code's bug.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <unordered_map>
#include <mutex>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace {

struct Traits : public OpenMesh::DefaultTraits {
    typedef OpenMesh::Vec3d Point;
    typedef OpenMesh::Vec3d Normal;
    typedef OpenMesh::Vec2d TexCoord2D;
};
typedef OpenMesh::TriMesh_ArrayKernelT<Traits> Mesh;

// OpenMesh's IO manager is a process-wide singleton: one reader or writer at a time.
std::mutex io_mutex;

void set_msg(char *msg, size_t cap, const std::string &s)
{
    if (msg && cap)
        std::snprintf(msg, cap, "%s", s.c_str());
}

template <class T> T *alloc_array(size_t n)
{
    void *p = std::malloc(n ? n * sizeof(T) : 1);
    if (!p)
        std::abort(); // out of memory: the one thing e3gen aborts on
    return static_cast<T *>(p);
}

void silence_openmesh()
{
    omerr().disable();
    omlog().disable();
    omout().disable();
}

// Per-corner UVs of face f, starting at the halfedge that points to the face's first vertex in
// fv order, so corners line up with the vertex triple.
// Exact-value key of a texture coordinate (its two doubles' bits) for the dedupe table.
struct UvKey {
    uint64_t a, b;
    bool operator==(const UvKey &o) const { return a == o.a && b == o.b; }
};
struct UvHash {
    size_t operator()(const UvKey &k) const
    {
        return (size_t)(k.a * 0x9E3779B97F4A7C15ull ^ (k.b + 0x632BE59BD9B4E019ull + (k.a << 6)));
    }
};

UvKey uv_key(double u, double v)
{
    UvKey k;
    u = u == 0 ? 0.0 : u; // -0 and +0 are one coordinate
    v = v == 0 ? 0.0 : v;
    std::memcpy(&k.a, &u, 8);
    std::memcpy(&k.b, &v, 8);
    return k;
}

void extract_faces(const Mesh &m, int with_uv, e3g_om_tri *out)
{
    std::unordered_map<UvKey, int32_t, UvHash> uv_index;
    std::vector<double> uvs;
    size_t f = 0;
    for (Mesh::FaceIter fi = m.faces_begin(); fi != m.faces_end(); ++fi, ++f) {
        int c = 0;
        for (Mesh::ConstFaceHalfedgeIter h = m.cfh_iter(*fi); h.is_valid() && c < 3; ++h, ++c) {
            out->faces[3 * f + c] = m.to_vertex_handle(*h).idx();
            if (!with_uv)
                continue;
            Mesh::TexCoord2D t = m.texcoord2D(*h);
            UvKey key = uv_key(t[0], t[1]);
            std::unordered_map<UvKey, int32_t, UvHash>::iterator it = uv_index.find(key);
            if (it == uv_index.end()) { // indices in order of first use: deterministic
                it = uv_index.insert(std::make_pair(key, (int32_t)(uvs.size() / 2))).first;
                uvs.push_back(t[0]);
                uvs.push_back(t[1]);
            }
            out->uv_faces[3 * f + c] = it->second;
        }
    }
    if (with_uv) {
        out->nuv = (int)(uvs.size() / 2);
        out->uv = alloc_array<double>(uvs.size());
        std::copy(uvs.begin(), uvs.end(), out->uv);
    }
}

int copy_out(const Mesh &m, int with_uv, e3g_om_tri *out)
{
    out->nv = (int)m.n_vertices();
    out->nf = (int)m.n_faces();
    out->verts = alloc_array<double>((size_t)out->nv * 3);
    for (Mesh::VertexIter vi = m.vertices_begin(); vi != m.vertices_end(); ++vi) {
        const Mesh::Point &p = m.point(*vi);
        for (int k = 0; k < 3; k++)
            out->verts[3 * (size_t)vi->idx() + k] = p[k];
    }
    out->faces = alloc_array<int32_t>((size_t)out->nf * 3);
    out->uv_faces = with_uv ? alloc_array<int32_t>((size_t)out->nf * 3) : NULL;
    extract_faces(m, with_uv, out);
    return 0;
}

// Adds face f; when the manifold kernel refuses it (a complex edge or vertex), the face gets its
// own copies of its three vertices, as OpenMesh's importer does, so no face is dropped.
// Returns the face and its three vertex handles in input corner order.
Mesh::FaceHandle add_face_always(Mesh &m, const e3g_om_tri *t, int f, Mesh::VertexHandle vh[3])
{
    for (int c = 0; c < 3; c++)
        vh[c] = m.vertex_handle((unsigned)t->faces[3 * f + c]);
    Mesh::FaceHandle fh = m.add_face(vh[0], vh[1], vh[2]);
    if (fh.is_valid())
        return fh;
    for (int c = 0; c < 3; c++)
        vh[c] = m.add_vertex(m.point(vh[c]));
    return m.add_face(vh[0], vh[1], vh[2]);
}

// The corner of face fh at vertex vh is the face halfedge pointing to vh (the three vertices of a
// face are distinct, so the match is unique).
void set_corner_uvs(Mesh &m, Mesh::FaceHandle fh, const Mesh::VertexHandle vh[3],
                    const e3g_om_tri *t, int f)
{
    for (Mesh::FaceHalfedgeIter h = m.fh_iter(fh); h.is_valid(); ++h)
        for (int c = 0; c < 3; c++)
            if (m.to_vertex_handle(*h) == vh[c]) {
                const double *uv = t->uv + 2 * (size_t)t->uv_faces[3 * f + c];
                m.set_texcoord2D(*h, Mesh::TexCoord2D(uv[0], uv[1]));
            }
}

// OpenMesh's OBJ writer lists the texcoords of every halfedge, boundary ones included. Those have
// no corner; give each the coordinate of a real corner at the same vertex (the face halfedge
// before its opposite), so no unset, nondeterministic value reaches the file.
void fill_boundary_uvs(Mesh &m)
{
    for (Mesh::HalfedgeIter h = m.halfedges_begin(); h != m.halfedges_end(); ++h)
        if (m.is_boundary(*h)) {
            Mesh::HalfedgeHandle inner = m.prev_halfedge_handle(m.opposite_halfedge_handle(*h));
            m.set_texcoord2D(*h, m.texcoord2D(inner));
        }
}

int build_mesh(const e3g_om_tri *t, Mesh &m, std::string &why)
{
    m.request_halfedge_texcoords2D();
    for (int v = 0; v < t->nv; v++)
        m.add_vertex(Mesh::Point(t->verts[3 * v], t->verts[3 * v + 1], t->verts[3 * v + 2]));
    for (int f = 0; f < t->nf; f++) {
        for (int c = 0; c < 3; c++) {
            int32_t i = t->faces[3 * f + c];
            int32_t u = t->uv_faces ? t->uv_faces[3 * f + c] : 0;
            if (i < 0 || i >= t->nv || u < 0 || (t->uv_faces && u >= t->nuv)) {
                why = "face " + std::to_string(f) + ": index out of range";
                return -1;
            }
        }
        Mesh::VertexHandle vh[3];
        Mesh::FaceHandle fh = add_face_always(m, t, f, vh);
        if (!fh.is_valid()) {
            why = "face " + std::to_string(f) + ": degenerate (repeats a vertex)";
            return -1;
        }
        if (t->uv_faces)
            set_corner_uvs(m, fh, vh, t, f);
    }
    if (t->uv_faces)
        fill_boundary_uvs(m);
    return 0;
}

} // namespace

extern "C" void e3g_om_tri_clear(e3g_om_tri *t)
{
    std::free(t->verts);
    std::free(t->faces);
    std::free(t->uv);
    std::free(t->uv_faces);
    std::memset(t, 0, sizeof *t);
}

extern "C" int e3g_om_read_obj_text(const char *text, size_t n, int with_uv, e3g_om_tri *out,
                                    char *msg, size_t msg_cap)
{
    std::memset(out, 0, sizeof *out);
    try {
        Mesh m;
        m.request_halfedge_texcoords2D();
        OpenMesh::IO::Options opt;
        if (with_uv)
            opt += OpenMesh::IO::Options::FaceTexCoord;
        std::istringstream is(std::string(text, n));
        bool ok;
        {
            std::lock_guard<std::mutex> lock(io_mutex);
            silence_openmesh();
            ok = OpenMesh::IO::read_mesh(m, is, ".obj", opt);
        }
        if (!ok) {
            set_msg(msg, msg_cap, "OpenMesh could not parse the OBJ");
            return -1;
        }
        if (with_uv && !opt.face_has_texcoord()) {
            set_msg(msg, msg_cap, "OpenMesh read no per-corner texture coordinates");
            return -1;
        }
        return copy_out(m, with_uv, out);
    } catch (const std::exception &e) {
        e3g_om_tri_clear(out);
        set_msg(msg, msg_cap, std::string("OpenMesh: ") + e.what());
        return -1;
    }
}

extern "C" int e3g_om_write_obj_text(const e3g_om_tri *t, int precision, char **text, size_t *n,
                                     char *msg, size_t msg_cap)
{
    *text = NULL;
    *n = 0;
    try {
        Mesh m;
        std::string why;
        if (build_mesh(t, m, why) != 0) {
            set_msg(msg, msg_cap, why);
            return -1;
        }
        OpenMesh::IO::Options opt;
        if (t->uv_faces)
            opt += OpenMesh::IO::Options::FaceTexCoord;
        std::ostringstream os;
        bool ok;
        {
            std::lock_guard<std::mutex> lock(io_mutex);
            silence_openmesh();
            ok = OpenMesh::IO::write_mesh(m, os, ".obj", opt, precision);
        }
        if (!ok) {
            set_msg(msg, msg_cap, "OpenMesh could not write the OBJ");
            return -1;
        }
        std::string s = os.str();
        *text = alloc_array<char>(s.size() + 1);
        std::memcpy(*text, s.c_str(), s.size() + 1);
        *n = s.size();
        return 0;
    } catch (const std::exception &e) {
        set_msg(msg, msg_cap, std::string("OpenMesh: ") + e.what());
        return -1;
    }
}
