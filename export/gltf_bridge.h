/* gltf_bridge.h — the glTF JSON of a .glb, written by tinygltf 2.7 (gltf_bridge.cpp; no C++ type
 * crosses). The caller describes a document as plain arrays (buffer views, accessors, one
 * primitive per mesh, nodes, skins) and gets its JSON text back; glb.c packs it with the binary
 * chunk.
 *
 * tinygltf 2.7 cannot write three things the splat writer needs: buffers without data (the GLB
 * chunk's byteLength, the EXT_meshopt_compression fallback buffer), bufferView extensions and
 * arbitrary primitive extension objects. Those are given as patches: a JSON pointer (RFC 6901,
 * "/bufferViews/3/extensions") and a JSON text set at that place after tinygltf serialised the
 * model (missing objects on the path are created). The patching uses jansson.
 *
 * Errors: 0 or -1 with err filled; no exception leaves the bridge. */
#ifndef E3G_GLTF_BRIDGE_H
#define E3G_GLTF_BRIDGE_H

#ifdef __cplusplus
extern "C" {
#endif

#include "e3g.h"

/* glTF numeric codes, as the specification spells them. */
enum {
    E3G_GLTF_BYTE = 5120, E3G_GLTF_UNSIGNED_BYTE = 5121, E3G_GLTF_SHORT = 5122,
    E3G_GLTF_UNSIGNED_SHORT = 5123, E3G_GLTF_UNSIGNED_INT = 5125, E3G_GLTF_FLOAT = 5126,
    E3G_GLTF_ARRAY_BUFFER = 34962, E3G_GLTF_POINTS = 0, E3G_GLTF_TRIANGLES = 4
};

typedef struct e3g_gltf_view {
    int buffer;
    size_t offset, length;
    int stride;             /* 0: tightly packed / not vertex data */
    int target;             /* 0 or E3G_GLTF_ARRAY_BUFFER */
} e3g_gltf_view;

typedef struct e3g_gltf_accessor {
    int view;               /* -1: no bufferView (data from an extension, e.g. Draco) */
    size_t offset;
    int component_type;     /* E3G_GLTF_FLOAT ... */
    int normalized;
    int64_t count;
    const char *type;       /* "SCALAR", "VEC3", "VEC4", "MAT4" */
    int nminmax;            /* 0 or the component count: min / max are written */
    double min[4], max[4];
} e3g_gltf_accessor;

typedef struct e3g_gltf_attr {
    const char *name;
    int accessor;
} e3g_gltf_attr;

typedef struct e3g_gltf_mesh {  /* one primitive */
    const char *name;
    int mode;               /* E3G_GLTF_POINTS / E3G_GLTF_TRIANGLES */
    int indices;            /* accessor or -1 */
    int nattr;
    const e3g_gltf_attr *attrs;
} e3g_gltf_mesh;

typedef struct e3g_gltf_node {
    const char *name;
    int mesh, skin;         /* -1 for none */
    int nchildren;
    const int *children;
    int has_t, has_r, has_s;
    double t[3], r[4], s[3];  /* translation, rotation (x, y, z, w), scale */
} e3g_gltf_node;

typedef struct e3g_gltf_skin {
    const char *name;
    int inverse_bind_matrices;  /* accessor (MAT4) */
    int skeleton;               /* node or -1 */
    int njoints;
    const int *joints;          /* nodes */
} e3g_gltf_skin;

typedef struct e3g_gltf_patch {
    const char *pointer;    /* "/buffers", "/meshes/0/primitives/0/extensions", ... */
    const char *json;       /* a JSON value */
} e3g_gltf_patch;

typedef struct e3g_gltf_doc {
    const char *generator;
    int nviews;       const e3g_gltf_view *views;
    int naccessors;   const e3g_gltf_accessor *accessors;
    int nmeshes;      const e3g_gltf_mesh *meshes;
    int nnodes;       const e3g_gltf_node *nodes;
    int nskins;       const e3g_gltf_skin *skins;
    int nscene_nodes; const int *scene_nodes;
    int nused;        const char *const *extensions_used;
    int nrequired;    const char *const *extensions_required;
    int npatches;     const e3g_gltf_patch *patches;
} e3g_gltf_doc;

/* Serialises d (tinygltf, then the patches) to compact JSON; *json is malloc'd and
 * NUL-terminated, *len excludes the NUL. */
int e3g_gltf_json(const e3g_gltf_doc *d, char **json, size_t *len, e3g_err *err);

#ifdef __cplusplus
}
#endif

#endif
