/* embree_device.h — the one place Embree devices are created and released (knn.c, the UV map,
 * meshrender.c), and turns Embree's error callback into our e3g_err messages.
 * The device is made with "threads=1": Embree's BVH builds are then serial, so the tree does not
 * depend on the machine's core count (our own thread pool runs the queries). Query results of
 * knn.h never depend on the tree anyway (exact answers, ties broken by index). */
#ifndef E3G_EMBREE_DEVICE_H
#define E3G_EMBREE_DEVICE_H

#include "e3g.h"

#include <embree3/rtcore.h>

typedef struct e3g_embree e3g_embree;

/* A device with its error callback installed. NULL with err filled when Embree cannot start. */
e3g_embree *e3g_embree_new(e3g_err *err);
void e3g_embree_free(e3g_embree *e);
RTCDevice e3g_embree_device(const e3g_embree *e);

/* Forgets any error Embree reported so far. */
void e3g_embree_clear(e3g_embree *e);
/* -1 with "<what>: Embree: <message> (<code>)" if Embree reported an error since the last
 * clear (the first one is kept: later ones are usually consequences), else 0. */
int e3g_embree_check(e3g_embree *e, const char *what, e3g_err *err);

#endif
