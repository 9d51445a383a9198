/* gltf_bridge.cpp — builds a tinygltf::Model from the plain description of gltf_bridge.h,
 * serialises it with TinyGLTF::WriteGltfSceneToStream, then applies the patches (what tinygltf
 * 2.7 cannot express) with jansson. Knows nothing of splats; glb.c decides the content. */
#include "gltf_bridge.h"

#include <cstdlib>
#include <cstring>
#include <exception>
#include <sstream>
#include <string>

#include <jansson.h>
#include <tiny_gltf.h>

namespace {

tinygltf::Model build_model(const e3g_gltf_doc *d)
{
    tinygltf::Model m;
    m.asset.version = "2.0";
    if (d->generator) m.asset.generator = d->generator;
    for (int i = 0; i < d->nviews; i++) {
        const e3g_gltf_view &v = d->views[i];
        tinygltf::BufferView bv;
        bv.buffer = v.buffer;
        bv.byteOffset = v.offset;
        bv.byteLength = v.length;
        bv.byteStride = size_t(v.stride);
        bv.target = v.target;
        m.bufferViews.push_back(bv);
    }
    for (int i = 0; i < d->naccessors; i++) {
        const e3g_gltf_accessor &a = d->accessors[i];
        tinygltf::Accessor ac;
        ac.bufferView = a.view;
        ac.byteOffset = a.offset;
        ac.componentType = a.component_type;
        ac.normalized = a.normalized != 0;
        ac.count = size_t(a.count);
        const std::string t = a.type;
        ac.type = t == "SCALAR" ? TINYGLTF_TYPE_SCALAR : t == "VEC2" ? TINYGLTF_TYPE_VEC2
                : t == "VEC3" ? TINYGLTF_TYPE_VEC3 : t == "VEC4" ? TINYGLTF_TYPE_VEC4
                : TINYGLTF_TYPE_MAT4;
        for (int c = 0; c < a.nminmax; c++) {
            ac.minValues.push_back(a.min[c]);
            ac.maxValues.push_back(a.max[c]);
        }
        m.accessors.push_back(ac);
    }
    for (int i = 0; i < d->nmeshes; i++) {
        const e3g_gltf_mesh &me = d->meshes[i];
        tinygltf::Mesh mesh;
        if (me.name) mesh.name = me.name;
        tinygltf::Primitive p;
        p.mode = me.mode;
        p.indices = me.indices;
        for (int k = 0; k < me.nattr; k++) p.attributes[me.attrs[k].name] = me.attrs[k].accessor;
        mesh.primitives.push_back(p);
        m.meshes.push_back(mesh);
    }
    for (int i = 0; i < d->nnodes; i++) {
        const e3g_gltf_node &n = d->nodes[i];
        tinygltf::Node node;
        if (n.name) node.name = n.name;
        node.mesh = n.mesh;
        node.skin = n.skin;
        for (int k = 0; k < n.nchildren; k++) node.children.push_back(n.children[k]);
        if (n.has_t) node.translation.assign(n.t, n.t + 3);
        if (n.has_r) node.rotation.assign(n.r, n.r + 4);
        if (n.has_s) node.scale.assign(n.s, n.s + 3);
        m.nodes.push_back(node);
    }
    for (int i = 0; i < d->nskins; i++) {
        const e3g_gltf_skin &s = d->skins[i];
        tinygltf::Skin skin;
        if (s.name) skin.name = s.name;
        skin.inverseBindMatrices = s.inverse_bind_matrices;
        skin.skeleton = s.skeleton;
        skin.joints.assign(s.joints, s.joints + s.njoints);
        m.skins.push_back(skin);
    }
    tinygltf::Scene scene;
    scene.nodes.assign(d->scene_nodes, d->scene_nodes + d->nscene_nodes);
    m.scenes.push_back(scene);
    m.defaultScene = 0;
    for (int i = 0; i < d->nused; i++) m.extensionsUsed.push_back(d->extensions_used[i]);
    for (int i = 0; i < d->nrequired; i++) m.extensionsRequired.push_back(d->extensions_required[i]);
    return m;
}

/* Sets value at pointer inside root (objects on the way are created; array indices must exist).
 * Takes ownership of value. */
int set_pointer(json_t *root, const char *pointer, json_t *value, e3g_err *err)
{
    if (pointer[0] != '/') {
        json_decref(value);
        return e3g_fail(err, "gltf: patch pointer '%s' must start with '/'", pointer);
    }
    json_t *cur = root;
    std::string p = pointer + 1;
    for (;;) {
        const size_t slash = p.find('/');
        const std::string key = p.substr(0, slash);
        const bool last = slash == std::string::npos;
        if (json_is_array(cur)) {
            char *end = nullptr;
            const long idx = strtol(key.c_str(), &end, 10);
            if (key.empty() || *end || idx < 0 || size_t(idx) >= json_array_size(cur)) {
                json_decref(value);
                return e3g_fail(err, "gltf: patch pointer '%s': no element '%s'", pointer,
                                key.c_str());
            }
            if (last) return json_array_set_new(cur, size_t(idx), value) == 0 ? 0
                       : e3g_fail(err, "gltf: patch '%s' failed", pointer);
            cur = json_array_get(cur, size_t(idx));
        } else if (json_is_object(cur)) {
            if (last) return json_object_set_new(cur, key.c_str(), value) == 0 ? 0
                       : e3g_fail(err, "gltf: patch '%s' failed", pointer);
            json_t *next = json_object_get(cur, key.c_str());
            if (!next) {
                next = json_object();
                json_object_set_new(cur, key.c_str(), next);
            }
            cur = next;
        } else {
            json_decref(value);
            return e3g_fail(err, "gltf: patch pointer '%s' crosses a non-container", pointer);
        }
        p = p.substr(slash + 1);
    }
}

int to_json(const e3g_gltf_doc *d, char **out, size_t *len, e3g_err *err)
{
    const tinygltf::Model m = build_model(d);
    tinygltf::TinyGLTF writer;
    std::ostringstream os;
    if (!writer.WriteGltfSceneToStream(&m, os, false, false))
        return e3g_fail(err, "gltf: tinygltf could not serialise the model");
    json_error_t je;
    json_t *root = json_loads(os.str().c_str(), 0, &je);
    if (!root)
        return e3g_fail(err, "gltf: tinygltf wrote JSON jansson cannot read (line %d: %s)",
                        je.line, je.text);
    for (int i = 0; i < d->npatches; i++) {
        json_t *v = json_loads(d->patches[i].json, JSON_DECODE_ANY, &je);
        if (!v) {
            json_decref(root);
            return e3g_fail(err, "gltf: patch '%s': bad JSON (%s)", d->patches[i].pointer,
                            je.text);
        }
        if (set_pointer(root, d->patches[i].pointer, v, err) < 0) {
            json_decref(root);
            return -1;
        }
    }
    char *s = json_dumps(root, JSON_COMPACT | JSON_PRESERVE_ORDER);
    json_decref(root);
    if (!s) return e3g_fail(err, "gltf: jansson could not write the JSON");
    *len = strlen(s);
    *out = static_cast<char *>(e3g_malloc(*len + 1));
    memcpy(*out, s, *len + 1);
    free(s);
    return 0;
}

} // namespace

extern "C" int e3g_gltf_json(const e3g_gltf_doc *d, char **json, size_t *len, e3g_err *err)
{
    *json = nullptr;
    *len = 0;
    try {
        return to_json(d, json, len, err);
    } catch (const std::exception &e) {
        return e3g_fail(err, "gltf: %s", e.what());
    } catch (...) {
        return e3g_fail(err, "gltf: unknown exception");
    }
}
