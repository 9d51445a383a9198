/* oiio_bridge.cpp — core/image/image.h through OpenImageIO 2.4: float pixels in, PNG (8-bit, values
 * rounded from [0,1], no colour conversion) or EXR (32-bit float) out, chosen by extension; reads
 * anything OIIO reads, as floats. Writes go to "<stem>.tmp.<pid>.<ext>" beside the target (OIIO
 * picks the format from the extension, so it must survive), are fsynced, then renamed. Alpha is
 * stored as given (unassociated): OIIO must not premultiply or un-premultiply. No C++ type or
 * exception crosses this file's C interface. */
#include <OpenImageIO/imageio.h>

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fcntl.h>
#include <string>
#include <unistd.h>
#include <vector>

extern "C" {
#include "image.h"
}

namespace {

/* "dir/out.png" -> "dir/out.tmp.<pid>.png"; no extension -> "<path>.tmp.<pid>". */
std::string temp_name(const std::string &path)
{
    std::string pid = ".tmp." + std::to_string((long)getpid());
    size_t slash = path.rfind('/');
    size_t dot = path.rfind('.');
    size_t base = slash == std::string::npos ? 0 : slash + 1;
    if (dot == std::string::npos || dot <= base)
        return path + pid;
    return path.substr(0, dot) + pid + path.substr(dot);
}

bool has_png_extension(const std::string &path)
{
    size_t n = path.size();
    if (n < 4)
        return false;
    std::string ext = path.substr(n - 4);
    for (char &c : ext)
        c = (char)std::tolower((unsigned char)c);
    return ext == ".png";
}

/* The most specific message OIIO has: the object's own, else the global one. */
template <class T> std::string oiio_message(T *obj)
{
    std::string m = obj ? obj->geterror() : std::string();
    if (m.empty())
        m = OIIO::geterror();
    if (m.empty())
        m = "unknown OpenImageIO error";
    /* OIIO messages can span lines; keep ours on one. */
    for (char &c : m)
        if (c == '\n')
            c = ' ';
    return m;
}

/* 8-bit quantisation: round(clamp(v, 0, 1) * 255); NaN counts as 0. */
std::vector<unsigned char> quantise8(const float *px, size_t n)
{
    std::vector<unsigned char> q(n);
    for (size_t i = 0; i < n; i++) {
        float v = px[i];
        v = v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f;
        q[i] = (unsigned char)std::lround(v * 255.0f);
    }
    return q;
}

OIIO::ImageSpec make_spec(int width, int height, int channels, OIIO::TypeDesc type)
{
    OIIO::ImageSpec spec(width, height, channels, type);
    if (channels == 1)
        spec.channelnames = {"Y"};
    if (channels == 4)
        spec.alpha_channel = 3;
    spec.attribute("oiio:UnassociatedAlpha", 1);
    return spec;
}

/* Writes the file at tmp; on failure fills err naming `path`. */
int write_tmp(const std::string &path, const std::string &tmp, const float *pixels, int width,
              int height, int channels, e3g_err *err)
{
    auto out = OIIO::ImageOutput::create(tmp);
    if (!out)
        return e3g_fail(err, "%s: cannot write image: no writer for this extension (%s)",
                        path.c_str(), oiio_message<OIIO::ImageOutput>(nullptr).c_str());
    bool png = has_png_extension(path);
    OIIO::ImageSpec spec = make_spec(width, height, channels,
                                     png ? OIIO::TypeDesc::UINT8 : OIIO::TypeDesc::FLOAT);
    if (!out->open(tmp, spec))
        return e3g_fail(err, "%s: cannot write image: %s", path.c_str(),
                        oiio_message(out.get()).c_str());
    bool ok;
    if (spec.format == OIIO::TypeDesc::UINT8) {
        std::vector<unsigned char> q = quantise8(pixels, (size_t)width * height * channels);
        ok = out->write_image(OIIO::TypeDesc::UINT8, q.data());
    } else {
        ok = out->write_image(OIIO::TypeDesc::FLOAT, pixels);
    }
    std::string msg = ok ? std::string() : oiio_message(out.get());
    if (!out->close() && ok) {
        ok = false;
        msg = oiio_message(out.get());
    }
    if (!ok)
        return e3g_fail(err, "%s: cannot write image: %s", path.c_str(), msg.c_str());
    return 0;
}

/* fsync the finished temp file so the rename never exposes an empty file after a crash. */
int sync_file(const std::string &path, const std::string &tmp, e3g_err *err)
{
    int fd = open(tmp.c_str(), O_RDONLY);
    if (fd < 0 || fsync(fd) != 0) {
        int e = errno;
        if (fd >= 0)
            close(fd);
        return e3g_fail(err, "%s: cannot flush image to disk: %s", path.c_str(), strerror(e));
    }
    close(fd);
    return 0;
}

int image_write(const char *cpath, const float *pixels, int width, int height, int channels,
                e3g_err *err)
{
    if (width <= 0 || height <= 0 || width > 65536 || height > 65536)
        return e3g_fail(err, "%s: image size %dx%d, expected 1..65536 per side", cpath, width,
                        height);
    if (channels != 1 && channels != 3 && channels != 4)
        return e3g_fail(err, "%s: %d channels, expected 1, 3 or 4", cpath, channels);
    if (!pixels)
        return e3g_fail(err, "%s: no pixels given", cpath);
    std::string path = cpath, tmp = temp_name(path);
    if (write_tmp(path, tmp, pixels, width, height, channels, err) != 0 ||
        sync_file(path, tmp, err) != 0) {
        std::remove(tmp.c_str());
        return -1;
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) {
        int e = errno;
        std::remove(tmp.c_str());
        return e3g_fail(err, "%s: cannot rename image into place: %s", cpath, strerror(e));
    }
    return 0;
}

/* Grey + alpha becomes RGBA, so callers see only 1, 3 or 4 channels. */
void expand_grey_alpha(std::vector<float> &px, size_t npix)
{
    std::vector<float> out(npix * 4);
    for (size_t i = 0; i < npix; i++) {
        out[4 * i + 0] = out[4 * i + 1] = out[4 * i + 2] = px[2 * i];
        out[4 * i + 3] = px[2 * i + 1];
    }
    px.swap(out);
}

int image_read(const char *cpath, float **pixels, int *width, int *height, int *channels,
               e3g_err *err)
{
    OIIO::ImageSpec config;
    config.attribute("oiio:UnassociatedAlpha", 1);
    auto in = OIIO::ImageInput::open(cpath, &config);
    if (!in)
        return e3g_fail(err, "%s: cannot read image: %s", cpath,
                        oiio_message<OIIO::ImageInput>(nullptr).c_str());
    const OIIO::ImageSpec &spec = in->spec();
    int w = spec.width, h = spec.height, ch = spec.nchannels;
    if (w <= 0 || h <= 0 || spec.depth > 1 || (int64_t)w * h > ((int64_t)1 << 30))
        return e3g_fail(err, "%s: image is %dx%dx%d, expected a 2D image of at most 2^30 pixels",
                        cpath, w, h, spec.depth);
    if (ch < 1 || ch > 4)
        return e3g_fail(err, "%s: image has %d channels, expected 1 to 4", cpath, ch);
    size_t npix = (size_t)w * h;
    std::vector<float> px(npix * ch);
    if (!in->read_image(0, 0, 0, ch, OIIO::TypeDesc::FLOAT, px.data()))
        return e3g_fail(err, "%s: cannot read image: %s", cpath, oiio_message(in.get()).c_str());
    in->close();
    if (ch == 2) {
        expand_grey_alpha(px, npix);
        ch = 4;
    }
    float *out = (float *)e3g_malloc(px.size() * sizeof(float));
    std::memcpy(out, px.data(), px.size() * sizeof(float));
    *pixels = out;
    *width = w;
    *height = h;
    *channels = ch;
    return 0;
}

} // namespace

extern "C" int e3g_image_write(const char *path, const float *pixels, int width, int height,
                               int channels, e3g_err *err)
{
    try {
        return image_write(path, pixels, width, height, channels, err);
    } catch (const std::exception &e) {
        return e3g_fail(err, "%s: cannot write image: %s", path, e.what());
    } catch (...) {
        return e3g_fail(err, "%s: cannot write image: unexpected exception", path);
    }
}

extern "C" int e3g_image_read(const char *path, float **pixels, int *width, int *height,
                              int *channels, e3g_err *err)
{
    try {
        return image_read(path, pixels, width, height, channels, err);
    } catch (const std::exception &e) {
        return e3g_fail(err, "%s: cannot read image: %s", path, e.what());
    } catch (...) {
        return e3g_fail(err, "%s: cannot read image: unexpected exception", path);
    }
}
