/* embree_device.c — Embree device lifetime and its error callback, for the bake library
 * (knn.c, bake/uvmap_bake.c) and the mesh renderer (meshrender.c). Keeps the first message Embree
 * reports; e3g_embree_check turns it into an e3g_err. Does not build scenes: each user does. */
#include "embree_device.h"

#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>

struct e3g_embree {
    RTCDevice device;
    pthread_mutex_t lock; /* guards msg: Embree may report from any thread */
    char msg[512];
};

static const char *code_name(enum RTCError code)
{
    switch (code) {
    case RTC_ERROR_NONE: return "no error";
    case RTC_ERROR_UNKNOWN: return "unknown error";
    case RTC_ERROR_INVALID_ARGUMENT: return "invalid argument";
    case RTC_ERROR_INVALID_OPERATION: return "invalid operation";
    case RTC_ERROR_OUT_OF_MEMORY: return "out of memory";
    case RTC_ERROR_UNSUPPORTED_CPU: return "unsupported CPU";
    case RTC_ERROR_CANCELLED: return "cancelled";
    }
    return "unrecognised error code";
}

static void on_error(void *user, enum RTCError code, const char *str)
{
    e3g_embree *e = user;
    pthread_mutex_lock(&e->lock);
    if (!e->msg[0])
        snprintf(e->msg, sizeof e->msg, "%s (%s)", str ? str : "", code_name(code));
    pthread_mutex_unlock(&e->lock);
}

e3g_embree *e3g_embree_new(e3g_err *err)
{
    RTCDevice dev = rtcNewDevice("threads=1");
    if (!dev) {
        e3g_fail(err, "cannot create an Embree device (%s)", code_name(rtcGetDeviceError(NULL)));
        return NULL;
    }
    e3g_embree *e = e3g_calloc(1, sizeof *e);
    e->device = dev;
    pthread_mutex_init(&e->lock, NULL);
    rtcSetDeviceErrorFunction(dev, on_error, e);
    return e;
}

void e3g_embree_free(e3g_embree *e)
{
    if (!e)
        return;
    rtcSetDeviceErrorFunction(e->device, NULL, NULL);
    rtcReleaseDevice(e->device);
    pthread_mutex_destroy(&e->lock);
    free(e);
}

RTCDevice e3g_embree_device(const e3g_embree *e)
{
    return e->device;
}

void e3g_embree_clear(e3g_embree *e)
{
    pthread_mutex_lock(&e->lock);
    e->msg[0] = '\0';
    pthread_mutex_unlock(&e->lock);
}

int e3g_embree_check(e3g_embree *e, const char *what, e3g_err *err)
{
    pthread_mutex_lock(&e->lock);
    int bad = e->msg[0] != '\0';
    if (bad)
        e3g_fail(err, "%s: Embree: %s", what, e->msg);
    pthread_mutex_unlock(&e->lock);
    return bad ? -1 : 0;
}
