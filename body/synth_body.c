/* synth_body.c — assembles the synthetic human as an e3g_body in the SMPL-X v1.0 key layout:
 * skeleton (synth_skeleton.c), closed shells per body part (synth_parts.c, synth_head.c), UV atlas
 * (synth_atlas.c), part labels, skinning weights and joint regressor (synth_skin.c,
 * synth_regressor.c), shapedirs (V,3,20) = 10 shape (synth_shape.c) + 10 expression
 * (synth_expr.c) components, hand pose basis (synth_hands.c). posedirs are all zero: the body has
 * no learned pose correctives. Everything is deterministic arithmetic: no randomness at all. */
#include "synth_body.h"

#include "config.h"
#include "synth_atlas.h"
#include "synth_blend.h"
#include "synth_rig.h"

#include <math.h>
#include <string.h>

void e3g_synth_opts_default(e3g_synth_opts *o)
{
    o->height = e3g_config_float(NULL, "body", "height"); /* the schema's default */
}

/* Face = the front half of the head (in front of the head centre), hands = palms and fingers
 * (left is +x), everything else body. */
static void label_parts(const e3g_smesh *m, const e3g_synth_skel *sk, int32_t *parts)
{
    for (int v = 0; v < m->nv; v++) {
        const e3g_shell *sh = &m->shells[m->vshell[v]];
        int32_t p = E3G_PART_BODY;
        if (sh->kind == E3G_SHELL_HEAD && m->v[3 * v + 2] >= sk->head_c[2])
            p = E3G_PART_FACE;
        else if (sh->kind == E3G_SHELL_PALM || sh->kind == E3G_SHELL_FINGER)
            p = sh->side ? E3G_PART_RHAND : E3G_PART_LHAND;
        parts[v] = p;
    }
}

static void copy_mesh(const e3g_smesh *m, e3g_body *b)
{
    memcpy(b->v_template, m->v, (size_t)m->nv * 3 * sizeof(double));
    memcpy(b->faces, m->f, (size_t)m->nf * 3 * sizeof(int32_t));
    memcpy(b->vt, m->vt, (size_t)m->nvt * 2 * sizeof(double));
    memcpy(b->ft, m->ft, (size_t)m->nf * 3 * sizeof(int32_t));
}

static int fill(const e3g_smesh *m, const e3g_synth_skel *sk, const e3g_synth_face *face,
                e3g_body *b, e3g_err *err)
{
    copy_mesh(m, b);
    label_parts(m, sk, b->parts);
    int ncols = E3G_SYNTH_NSHAPE + E3G_SYNTH_NEXPR;
    e3g_synth_shape_dirs(m, sk, b->shapedirs, ncols, 0);
    e3g_synth_expr_dirs(m, sk, face, b->shapedirs, ncols, E3G_SYNTH_NSHAPE);
    memset(b->posedirs, 0, (size_t)m->nv * 3 * E3G_NPOSE_FEAT * sizeof(double));
    e3g_synth_skin(m, sk, face, b->weights);
    if (e3g_synth_regressor(m, sk, b->J_regressor, err) < 0)
        return -1;
    memcpy(b->parents, e3g_smplx_parents, sizeof b->parents);
    e3g_synth_hands(sk, b->hands_components_l, b->hands_components_r, b->hands_mean_l,
                    b->hands_mean_r);
    return 0;
}

int e3g_synth_body_build(const e3g_synth_opts *o, e3g_body **out, e3g_err *err)
{
    *out = NULL;
    e3g_synth_opts def;
    if (!o) {
        e3g_synth_opts_default(&def);
        o = &def;
    }
    if (!(o->height >= 0.5 && o->height <= 2.5))
        return e3g_fail(err, "synthetic body: option 'height' = %g: expected a stature in metres "
                        "between 0.5 and 2.5", o->height);
    e3g_synth_skel sk;
    e3g_synth_skeleton(o->height, &sk);
    e3g_smesh m;
    e3g_smesh_init(&m);
    e3g_synth_face face;
    e3g_synth_add_limbs(&m, &sk);
    e3g_synth_add_head(&m, &sk, &face);
    e3g_synth_pack_atlas(&m);
    e3g_body *b = e3g_body_alloc(m.nv, m.nf, m.nvt, E3G_SYNTH_NSHAPE + E3G_SYNTH_NEXPR,
                                 E3G_SYNTH_NSHAPE);
    int rc = fill(&m, &sk, &face, b, err);
    e3g_smesh_free(&m);
    if (rc < 0) {
        e3g_body_free(b);
        return -1;
    }
    *out = b;
    return 0;
}
