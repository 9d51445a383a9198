/* preview.h — PNG previews of a body model, by Embree ray casting through core/meshrender:
 * T-pose and one posed frame (bent elbows, spread fingers, open jaw), each from the front and the
 * side: DIR/tpose_front.png, DIR/tpose_side.png, DIR/posed_front.png, DIR/posed_side.png. */
#ifndef E3G_PREVIEW_H
#define E3G_PREVIEW_H

#include "body.h"

/* size: image height in pixels (width = height * 3 / 4 rounded to even); 0 means 768. */
int e3g_body_preview(const e3g_body *b, const char *dir, int size, e3g_err *err);

/* The posed frame used by the preview (also handy for tests). */
void e3g_preview_pose(const e3g_body *b, e3g_pose_params *p);

#endif
