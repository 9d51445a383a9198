/* config_schema.c — every section and key the config file may hold, with type, default, range
 * and one line of help. This is a plain table on purpose: each later stage adds its own section
 * here (grouped by section, in the order the README lists them), and nothing else needs to change.
 * Defaults are written as they would appear in the file; config.c validates them like user input.
 * min/max are the inclusive range for INT and FLOAT keys and are ignored for other types. */
#include "config.h"

#define INT_MAX31 2147483647.0 /* 2^31 - 1: seeds stay within a signed 32-bit int */

const e3g_cfg_key e3g_config_schema[] = {
    /* [pipeline] — the driver */
    {"pipeline", "work_dir", E3G_CFG_STRING, "work", 0, 0, NULL,
     "where artifacts go, relative to the current directory"},
    {"pipeline", "seed", E3G_CFG_INT, "0", 0, INT_MAX31, NULL,
     "seed of every random choice in the pipeline"},

    /* [body] — e3g-body */
    {"body", "model", E3G_CFG_STRING, "", 0, 0, NULL,
     "empty = synthetic body; else path to the official SMPL-X .npz"},
    {"body", "height", E3G_CFG_FLOAT, "1.70", 1.0, 2.5, NULL,
     "stature of the synthetic body in metres"},
    {"body", "preview", E3G_CFG_BOOL, "true", 0, 0, NULL,
     "write preview PNGs to body/preview/"},
    {"body", "preview_size", E3G_CFG_INT, "768", 64, 4096, NULL,
     "side of the preview images in pixels"},

    /* [subdiv] — e3g-subdiv */
    {"subdiv", "level", E3G_CFG_INT, "1", 0, 4, NULL,
     "uniform refinement levels (each splits every triangle into 4)"},
    {"subdiv", "scheme", E3G_CFG_ENUM, "linear", 0, 0, "linear|loop",
     "linear: exact midpoint split as the paper; loop: smooth Loop subdivision"},
    {"subdiv", "num_betas", E3G_CFG_INT, "10", 0, 300, NULL,
     "shape components kept in the dense template; clamped to what the model has"},
    {"subdiv", "num_expression", E3G_CFG_INT, "10", 0, 100, NULL,
     "expression components kept in the dense template; clamped to what the model has"},
    {"subdiv", "posedirs", E3G_CFG_BOOL, "true", 0, 0, NULL,
     "keep pose-corrective blendshapes in the dense template and anchors"},

    /* [bake] — e3g-bake */
    {"bake", "uv_size", E3G_CFG_INT, "128", 8, 4096, NULL,
     "side of the UV map (texel -> surface point); the paper's features plane is 256"},
    {"bake", "volume_d", E3G_CFG_INT, "16", 2, 1024, NULL,
     "skinning volume extent along z (depth), as the paper's 16x64x64"},
    {"bake", "volume_h", E3G_CFG_INT, "64", 2, 1024, NULL,
     "skinning volume extent along y (height)"},
    {"bake", "volume_w", E3G_CFG_INT, "64", 2, 1024, NULL,
     "skinning volume extent along x (width)"},
    {"bake", "knn", E3G_CFG_INT, "10", 1, 63, NULL,
     "nearest dense vertices averaged per voxel (inverse-distance weights 1/d)"},
    {"bake", "dist_min", E3G_CFG_FLOAT, "3e-5", 1e-12, 1.0, NULL,
     "lower clamp of the voxel-vertex distance in the IDW weights (metres)"},
    {"bake", "dist_max", E3G_CFG_FLOAT, "0.1", 1e-9, 100.0, NULL,
     "upper clamp of the voxel-vertex distance in the IDW weights (metres)"},
    {"bake", "bbox_scale", E3G_CFG_FLOAT, "1.2", 1.0, 4.0, NULL,
     "skinning volume box: centred on the dense vertices' box, half-extent times this"},

    /* [scans] — e3g-scans */
    {"scans", "source", E3G_CFG_ENUM, "synthetic", 0, 0, "synthetic|thuman2",
     "synthetic: clothed subjects made from the body model; thuman2: a THuman2.0-layout folder"},
    {"scans", "subjects", E3G_CFG_INT, "24", 1, 100000, NULL,
     "number of synthetic subjects (s0000, s0001, ...)"},
    {"scans", "texture_size", E3G_CFG_INT, "512", 64, 8192, NULL,
     "side of a synthetic subject's texture atlas in texels"},
    {"scans", "thuman_dir", E3G_CFG_STRING, "", 0, 0, NULL,
     "thuman2: folder of <id>/<id>.obj + texture (+ smplx_param.pkl unless smplx_dir is set)"},
    {"scans", "smplx_dir", E3G_CFG_STRING, "", 0, 0, NULL,
     "thuman2: folder of <id>/smplx_param.pkl fits (THuman2.0_smplx); empty = beside each OBJ"},
    {"scans", "max_scans", E3G_CFG_INT, "0", 0, 1000000, NULL,
     "thuman2: use only the first N scan folders by name (0 = all)"},
    {"scans", "allow_failures", E3G_CFG_BOOL, "false", 0, 0, NULL,
     "true: scans that fail to load are skipped with a warning and the stage still succeeds"},

    /* [views] — e3g-views */
    {"views", "azimuths", E3G_CFG_INT, "18", 1, 99, NULL,
     "cameras per ring, evenly spaced in azimuth from the front (+z); paper: 18"},
    {"views", "elevations", E3G_CFG_INT, "3", 1, 9, NULL,
     "rings: 1 = polar angle pi/2 only; n > 1 evenly from pi/2 - 0.4 to pi/2 + 0.4; paper: 3"},
    {"views", "resolution", E3G_CFG_INT, "256", 16, 4096, NULL,
     "side of the square views in pixels; focal 5000 * resolution / 1024 px; paper: 1024"},
    {"views", "shading", E3G_CFG_ENUM, "unlit", 0, 0, "unlit|lambert",
     "unlit: texture colour; lambert: ambient + one world-fixed directional light"},
    {"views", "antialias", E3G_CFG_BOOL, "true", 0, 0, NULL,
     "2x2 stratified samples per pixel (fixed offsets 0.25, 0.75), box-averaged"},
    {"views", "sheet_identities", E3G_CFG_INT, "6", 0, 64, NULL,
     "rows of views/contact_sheet.png (first identities by name); 0 = no contact sheet"},
    {"views", "sheet_views", E3G_CFG_INT, "6", 1, 99, NULL,
     "columns of the contact sheet: azimuths of the middle ring, evenly spaced"},

    {NULL, NULL, 0, NULL, 0, 0, NULL, NULL},
};
