/* volvault animate: renders an animation file's frames (key frames and the steps between
 * them, docs/ANIMATION.md), each converged, into numbered PNG files (resumable) or an H.264
 * MP4 through Debian's FFmpeg libraries. */
#define _GNU_SOURCE
#include <errno.h>
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include <dlfcn.h>

#include "render_cli.h"

/* FFmpeg's libraries are opened by `animate` alone (dlopen), so that the other commands do
 * not load them and the dozens of codec libraries they pull in (a process's resident memory
 * and start-up time). The headers give the types and the libraries' major versions. */
#define FF_FUNCS(X)                                                                            \
    X(0, avformat_alloc_output_context2) X(0, avformat_new_stream) X(0, avio_open)             \
    X(0, avformat_write_header) X(0, av_interleaved_write_frame) X(0, av_write_trailer)        \
    X(0, avio_closep) X(0, avformat_free_context) X(1, avcodec_find_encoder_by_name)           \
    X(1, avcodec_find_encoder) X(1, avcodec_alloc_context3) X(1, avcodec_open2)                \
    X(1, avcodec_parameters_from_context) X(1, avcodec_send_frame)                             \
    X(1, avcodec_receive_packet) X(1, av_packet_alloc) X(1, av_packet_free)                    \
    X(1, av_packet_rescale_ts) X(1, avcodec_free_context) X(2, av_frame_alloc)                 \
    X(2, av_frame_free) X(2, av_frame_get_buffer) X(2, av_frame_make_writable) X(2, av_opt_set) \
    X(2, av_strerror) X(2, av_log_set_level) X(3, sws_getContext) X(3, sws_scale)              \
    X(3, sws_freeContext)

static struct {
#define X(lib, fn) __typeof__(&fn) p_##fn;
    FF_FUNCS(X)
#undef X
} ff;

/* Opens the four libraries once; 0 and an error line when one is missing. */
static int ff_load(void)
{
    static int done, ok;
    if (done)
        return ok;
    done = 1;
    char names[4][64];
    snprintf(names[0], sizeof names[0], "libavformat.so.%d", LIBAVFORMAT_VERSION_MAJOR);
    snprintf(names[1], sizeof names[1], "libavcodec.so.%d", LIBAVCODEC_VERSION_MAJOR);
    snprintf(names[2], sizeof names[2], "libavutil.so.%d", LIBAVUTIL_VERSION_MAJOR);
    snprintf(names[3], sizeof names[3], "libswscale.so.%d", LIBSWSCALE_VERSION_MAJOR);
    void *h[4];
    for (int i = 0; i < 4; i++)
        if ((h[i] = dlopen(names[i], RTLD_NOW | RTLD_LOCAL)) == NULL) {
            vv_log_error("animate: cannot load %s (FFmpeg's libraries, for movies): %s",
                         names[i], dlerror());
            return 0;
        }
#define X(lib, fn)                                                                             \
    {                                                                                          \
        void *sym = dlsym(h[lib], #fn);                                                        \
        if (sym == NULL) {                                                                     \
            vv_log_error("animate: %s has no %s", names[lib], #fn);                            \
            return 0;                                                                          \
        }                                                                                      \
        memcpy(&ff.p_##fn, &sym, sizeof sym);                                                  \
    }
    FF_FUNCS(X)
#undef X
    ok = 1;
    return 1;
}

/* From here the calls go through the loaded table. */
#define avformat_alloc_output_context2 ff.p_avformat_alloc_output_context2
#define avformat_new_stream ff.p_avformat_new_stream
#define avio_open ff.p_avio_open
#define avformat_write_header ff.p_avformat_write_header
#define av_interleaved_write_frame ff.p_av_interleaved_write_frame
#define av_write_trailer ff.p_av_write_trailer
#define avio_closep ff.p_avio_closep
#define avformat_free_context ff.p_avformat_free_context
#define avcodec_find_encoder_by_name ff.p_avcodec_find_encoder_by_name
#define avcodec_find_encoder ff.p_avcodec_find_encoder
#define avcodec_alloc_context3 ff.p_avcodec_alloc_context3
#define avcodec_open2 ff.p_avcodec_open2
#define avcodec_parameters_from_context ff.p_avcodec_parameters_from_context
#define avcodec_send_frame ff.p_avcodec_send_frame
#define avcodec_receive_packet ff.p_avcodec_receive_packet
#define av_packet_alloc ff.p_av_packet_alloc
#define av_packet_free ff.p_av_packet_free
#define av_packet_rescale_ts ff.p_av_packet_rescale_ts
#define avcodec_free_context ff.p_avcodec_free_context
#define av_frame_alloc ff.p_av_frame_alloc
#define av_frame_free ff.p_av_frame_free
#define av_frame_get_buffer ff.p_av_frame_get_buffer
#define av_frame_make_writable ff.p_av_frame_make_writable
#define av_opt_set ff.p_av_opt_set
#define av_strerror ff.p_av_strerror
#define av_log_set_level ff.p_av_log_set_level
#define sws_getContext ff.p_sws_getContext
#define sws_scale ff.p_sws_scale
#define sws_freeContext ff.p_sws_freeContext

const char vv_usage_animate[] =
    "usage: volvault animate ANIM.json -o OUT.mp4|DIR/%04d.png [options] [render options]\n"
    "\n"
    "Renders the animation's frames (docs/ANIMATION.md): its key frames (view, TF, label\n"
    "overrides, cuts, lights, volume transforms) and the steps between them, orientations by\n"
    "slerp, each frame converged (or at --pixel-error). OUT.mp4 is H.264 in MP4 (even width\n"
    "and height); a pattern with one %d (such as frames/%04d.png) writes numbered PNG files,\n"
    "each atomically, so that --resume goes on after the last whole frame.\n"
    "  --fps N        frames per second of the movie (default: the file's, else 25)\n"
    "  --size WxH     frame size (default: the file's, else 512x512)\n"
    "  --frames A-B   only frames A..B (0-based, inclusive)\n"
    "  --resume       PNG output: frames whose file exists are not rendered again\n"
    "  --crf Q        H.264 quality, 0 (lossless) .. 51 (default 18)\n"
    "  --quiet        no progress bar\n"
    "Render options (--step, --pixel-error, --max-wait, --cpu-cache, --gpu-cache, --mode,\n"
    "--labels-mode, ...) are those of 'volvault render'.\n";

typedef struct anim_opts {
    int fps, resume, quiet, crf;
    long first, last;
} anim_opts;

static int anim_extra(void *ctx, vv_args *a, const char *arg)
{
    anim_opts *o = ctx;
    uint64_t v;
    if (vv_args_opt(a, arg, "--fps")) {
        if (vv_args_u64(a, "--fps", 1, 240, &v) == 0)
            o->fps = (int)v;
        return a->bad ? -1 : 1;
    }
    if (vv_args_opt(a, arg, "--crf")) {
        if (vv_args_u64(a, "--crf", 0, 51, &v) == 0)
            o->crf = (int)v;
        return a->bad ? -1 : 1;
    }
    if (vv_args_opt(a, arg, "--frames")) {
        long x, y;
        char c;
        if (!a->value || sscanf(a->value, "%ld-%ld%c", &x, &y, &c) != 2 || x < 0 || y < x)
            return vv_args_fail(a, "--frames wants A-B with 0 <= A <= B, got '%s'",
                                a->value ? a->value : ""), -1;
        o->first = x;
        o->last = y;
        return 1;
    }
    if (vv_args_flag(a, arg, "--resume")) {
        o->resume = 1;
        return 1;
    }
    if (vv_args_flag(a, arg, "--quiet")) {
        o->quiet = 1;
        return 1;
    }
    return 0;
}

/* A printf pattern with exactly one integer conversion (%d or %0Nd) and no other. */
static int png_pattern(const char *out)
{
    size_t n = strlen(out);
    if (n < 4 || strcasecmp(out + n - 4, ".png") != 0)
        return 0;
    int convs = 0;
    for (const char *p = out; *p; p++) {
        if (*p != '%')
            continue;
        p++;
        if (*p == '%')
            continue;
        while (*p >= '0' && *p <= '9')
            p++;
        if (*p != 'd')
            return -1;
        convs++;
    }
    return convs == 1 ? 1 : -1;
}

static int mkdirs(const char *path)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s", path);
    for (char *p = tmp + 1; *p; p++)
        if (*p == '/') {
            *p = '\0';
            if (mkdir(tmp, 0777) != 0 && errno != EEXIST)
                return -1;
            *p = '/';
        }
    return 0;
}

/* ---- the movie ---- */

typedef struct movie {
    AVFormatContext *fmt;
    AVCodecContext *enc;
    AVStream *st;
    AVFrame *frame;
    AVPacket *pkt;
    struct SwsContext *sws;
    int64_t next_pts;
    int opened;
} movie;

static int av_fail(const char *path, const char *what, int code)
{
    char buf[256];
    av_strerror(code, buf, sizeof buf);
    vv_log_error("animate: %s: %s: %s", path, what, buf);
    return 1;
}

static int movie_open(movie *mv, const char *path, int w, int h, int fps, int crf)
{
    memset(mv, 0, sizeof *mv);
    if (!ff_load())
        return 1;
    av_log_set_level(AV_LOG_ERROR); /* the encoder's statistics are not for the user */
    int rc = avformat_alloc_output_context2(&mv->fmt, NULL, "mp4", path);
    if (rc < 0 || mv->fmt == NULL)
        return av_fail(path, "no MP4 muxer", rc);
    const AVCodec *codec = avcodec_find_encoder_by_name("libx264");
    if (codec == NULL)
        codec = avcodec_find_encoder(AV_CODEC_ID_H264);
    if (codec == NULL) {
        vv_log_error("animate: %s: this FFmpeg has no H.264 encoder", path);
        return 1;
    }
    mv->st = avformat_new_stream(mv->fmt, NULL);
    mv->enc = avcodec_alloc_context3(codec);
    mv->frame = av_frame_alloc();
    mv->pkt = av_packet_alloc();
    if (!mv->st || !mv->enc || !mv->frame || !mv->pkt) {
        vv_log_error("animate: %s: out of memory", path);
        return 1;
    }
    mv->enc->width = w;
    mv->enc->height = h;
    mv->enc->time_base = (AVRational){1, fps};
    mv->enc->framerate = (AVRational){fps, 1};
    mv->enc->pix_fmt = AV_PIX_FMT_YUV420P;
    mv->enc->gop_size = 2 * fps;
    if (mv->fmt->oformat->flags & AVFMT_GLOBALHEADER)
        mv->enc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    char q[16];
    snprintf(q, sizeof q, "%d", crf);
    av_opt_set(mv->enc->priv_data, "crf", q, 0);
    av_opt_set(mv->enc->priv_data, "preset", "medium", 0);
    if ((rc = avcodec_open2(mv->enc, codec, NULL)) < 0)
        return av_fail(path, "cannot open the H.264 encoder", rc);
    if ((rc = avcodec_parameters_from_context(mv->st->codecpar, mv->enc)) < 0)
        return av_fail(path, "codec parameters", rc);
    mv->st->time_base = mv->enc->time_base;
    mv->frame->format = AV_PIX_FMT_YUV420P;
    mv->frame->width = w;
    mv->frame->height = h;
    if ((rc = av_frame_get_buffer(mv->frame, 0)) < 0)
        return av_fail(path, "frame buffer", rc);
    mv->sws = sws_getContext(w, h, AV_PIX_FMT_RGB24, w, h, AV_PIX_FMT_YUV420P, SWS_BICUBIC, NULL,
                             NULL, NULL);
    if (mv->sws == NULL) {
        vv_log_error("animate: %s: no RGB to YUV conversion", path);
        return 1;
    }
    if ((rc = avio_open(&mv->fmt->pb, path, AVIO_FLAG_WRITE)) < 0)
        return av_fail(path, "cannot create", rc);
    if ((rc = avformat_write_header(mv->fmt, NULL)) < 0)
        return av_fail(path, "cannot write the MP4 header", rc);
    mv->opened = 1;
    return 0;
}

/* Sends frame (or NULL: the end) and writes every packet the encoder has. */
static int movie_send(movie *mv, const char *path, AVFrame *f)
{
    int rc = avcodec_send_frame(mv->enc, f);
    if (rc < 0)
        return av_fail(path, "encoding", rc);
    for (;;) {
        rc = avcodec_receive_packet(mv->enc, mv->pkt);
        if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF)
            return 0;
        if (rc < 0)
            return av_fail(path, "encoding", rc);
        if (mv->pkt->duration == 0)
            mv->pkt->duration = 1; /* one frame: else the MP4's edit list ends at the last pts */
        av_packet_rescale_ts(mv->pkt, mv->enc->time_base, mv->st->time_base);
        mv->pkt->stream_index = mv->st->index;
        rc = av_interleaved_write_frame(mv->fmt, mv->pkt);
        if (rc < 0)
            return av_fail(path, "writing", rc);
    }
}

static int movie_frame(movie *mv, const char *path, const uint8_t *rgb)
{
    int rc = av_frame_make_writable(mv->frame);
    if (rc < 0)
        return av_fail(path, "frame buffer", rc);
    const uint8_t *src[1] = {rgb};
    int stride[1] = {3 * mv->enc->width};
    sws_scale(mv->sws, src, stride, 0, mv->enc->height, mv->frame->data, mv->frame->linesize);
    mv->frame->pts = mv->next_pts++;
    return movie_send(mv, path, mv->frame);
}

static int movie_close(movie *mv, const char *path, int ok)
{
    int rc = 0;
    if (mv->opened && ok) {
        rc = movie_send(mv, path, NULL);
        int r2 = av_write_trailer(mv->fmt);
        if (rc == 0 && r2 < 0)
            rc = av_fail(path, "cannot finish the MP4", r2);
    }
    if (mv->fmt && mv->fmt->pb)
        avio_closep(&mv->fmt->pb);
    sws_freeContext(mv->sws);
    av_frame_free(&mv->frame);
    av_packet_free(&mv->pkt);
    avcodec_free_context(&mv->enc);
    avformat_free_context(mv->fmt);
    return rc;
}

/* ---- frames ---- */

/* A TF object's text from animated points. */
static char *tf_text(const vv_anim_state_t *st)
{
    size_t cap = 64 + (size_t)st->tf_n * 5 * 26;
    char *t = malloc(cap);
    if (t == NULL)
        return NULL;
    size_t n = (size_t)snprintf(t, cap, "{%s\"points\": [",
                                st->tf_normalized ? "\"space\": \"normalized\", " : "");
    for (int j = 0; j < st->tf_n; j++)
        n += (size_t)snprintf(t + n, cap - n, "%s[%.9g, %.9g, %.9g, %.9g, %.9g]", j ? ", " : "",
                              st->tf[j][0], st->tf[j][1], st->tf[j][2], st->tf[j][3],
                              st->tf[j][4]);
    snprintf(t + n, cap - n, "]}");
    return t;
}

typedef struct anim_run {
    const vv_anim *an;
    render_scene *sc;
    vv_world base;
    vv_tf *tf;             /* this frame's TF (when the keys give one) */
    const char *labels;    /* the label overrides now applied */
    vv_label_lut *luts[VV_MAX_VOLUMES];
    double centre[VV_MAX_VOLUMES][3];
} anim_run;

/* The world of a frame: the scene's with the frame's TF, cuts, lights, labels and volume
 * transforms. */
static int frame_world(anim_run *ar, int f, vv_world *w, vv_error *err)
{
    vv_anim_state_t *st = malloc(sizeof *st);
    if (st == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    vv_anim_state(ar->an, f, st);
    *w = ar->base;
    int rc = VV_OK;
    if (st->have_tf) {
        char *t = st->tf_json ? strdup(st->tf_json) : tf_text(st);
        vv_tf *nt = NULL;
        rc = t ? vv_tf_parse(&nt, t, strlen(t), "tf", vv_store_meta_get(w->volumes[0].store),
                             NULL, err)
               : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        free(t);
        if (rc == VV_OK) {
            vv_tf_destroy(ar->tf);
            ar->tf = nt;
            for (int i = 0; i < w->volume_count; i++)
                w->volumes[i].tf = nt;
        }
    }
    if (rc == VV_OK && st->have_cuts) {
        w->cut_count = st->cut_count;
        memcpy(w->cuts, st->cuts, sizeof w->cuts);
    }
    if (rc == VV_OK && st->have_lights) {
        w->light_count = st->light_count;
        memcpy(w->lights, st->lights, sizeof w->lights);
    }
    for (int i = 0; rc == VV_OK && i < st->nxf && i < w->volume_count; i++) {
        if (!st->xf[i].set)
            continue;
        double x[16];
        vv_anim_xform_matrix(&st->xf[i], x);
        /* About the volume's centre: p -> A (p - c) + c + t. */
        const double *c = ar->centre[i];
        for (int r = 0; r < 3; r++)
            x[4 * r + 3] += c[r] - (x[4 * r] * c[0] + x[4 * r + 1] * c[1] + x[4 * r + 2] * c[2]);
        vv_volume_desc *v = &w->volumes[i];
        double m[16], t[3];
        for (int r = 0; r < 3; r++) {
            for (int k = 0; k < 4; k++)
                m[4 * r + k] = x[4 * r] * v->matrix[k] + x[4 * r + 1] * v->matrix[4 + k] +
                               x[4 * r + 2] * v->matrix[8 + k];
            t[r] = x[4 * r] * v->translate[0] + x[4 * r + 1] * v->translate[1] +
                   x[4 * r + 2] * v->translate[2] + x[4 * r + 3];
        }
        memcpy(v->matrix, m, 12 * sizeof *m);
        memcpy(v->translate, t, sizeof t);
    }
    if (rc == VV_OK && st->labels != ar->labels) {
        /* New overrides: each volume with a label table gets a fresh one with them. */
        for (int i = 0; rc == VV_OK && i < w->volume_count; i++) {
            if (ar->base.volumes[i].lut == NULL)
                continue;
            vv_label_lut *l = NULL;
            rc = vv_label_lut_create(&l, vv_store_meta_get(w->volumes[i].store), NULL, err);
            if (rc == VV_OK && st->labels)
                rc = vv_label_lut_apply(l, st->labels, err);
            if (rc != VV_OK) {
                vv_label_lut_destroy(l);
                break;
            }
            vv_label_lut_destroy(ar->luts[i]);
            ar->luts[i] = l;
        }
        ar->labels = st->labels;
    }
    for (int i = 0; i < w->volume_count; i++)
        if (ar->luts[i])
            w->volumes[i].lut = ar->luts[i];
    free(st);
    return rc;
}

int vv_cmd_animate(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "animate");
    render_opts o;
    vv_render_opts_init(&o);
    anim_opts ao = {.crf = 18, .first = 0, .last = -1};
    if (vv_render_opts_parse(&o, &a, anim_extra, &ao))
        return 2;
    if (o.store == NULL || o.out == NULL)
        return vv_args_fail(&a, "needs ANIM.json and -o OUT.mp4|DIR/%%04d.png (see 'volvault "
                                "help animate')");
    const char *file = o.store;
    int png = png_pattern(o.out);
    size_t ol = strlen(o.out);
    int mp4 = ol >= 4 && strcasecmp(o.out + ol - 4, ".mp4") == 0;
    if (png < 0)
        return vv_args_fail(&a, "-o %s: a PNG pattern holds one %%d (frames/%%04d.png)", o.out);
    if (!png && !mp4)
        return vv_args_fail(&a, "-o %s: OUT.mp4, or a pattern such as frames/%%04d.png", o.out);
    if (ao.resume && !png)
        return vv_args_fail(&a, "--resume needs PNG output (a movie is written whole)");
    char *text;
    size_t len;
    vv_error err = {0};
    vv_anim an;
    if (vv_read_file(file, 16u << 20, &text, &len, &err) != VV_OK) {
        vv_log_error("animate: %s", err.msg);
        return 1;
    }
    int prc = vv_anim_parse(&an, text, len, file, &err);
    free(text);
    if (prc != VV_OK) {
        vv_log_error("animate: %s", err.msg);
        return 1;
    }
    if (ao.fps)
        an.fps = ao.fps;
    if (an.from_log) {
        /* An interaction log: its first view state's mode, label mode, shading and ray
         * tracer, unless the command line gives them. */
        if (an.set.mode >= 0 && !o.set_mode)
            o.s.mode = (vv_render_mode)an.set.mode;
        if (!isnan(an.set.iso) && !o.have_iso) {
            o.iso = an.set.iso;
            o.have_iso = 1;
        }
        if (an.set.shading == 0)
            o.no_shading = 1;
        if (an.set.trace >= 0 && !o.set_trace)
            o.s.trace = an.set.trace;
        if (an.set.labels >= 0 && !o.set_labels_mode)
            o.s.labels = an.set.labels;
        if (an.set.label2 >= 0 && !o.set_label_channel)
            o.s.label_channel = an.set.label2 ? VV_CH_LABEL2 : VV_CH_LABEL;
    }
    if (o.have_size) {
        an.width = o.width;
        an.height = o.height;
    }
    if (mp4 && (an.width % 2 || an.height % 2)) {
        vv_log_error("animate: %s: H.264 wants an even width and height, not %dx%d", o.out,
                     an.width, an.height);
        vv_anim_free(&an);
        return 2;
    }
    long last = ao.last >= 0 && ao.last < an.frames - 1 ? ao.last : an.frames - 1;
    if (ao.first > last) {
        vv_log_error("animate: --frames %ld-%ld: the animation has frames 0..%d", ao.first,
                     ao.last, an.frames - 1);
        vv_anim_free(&an);
        return 2;
    }
    o.store = an.scene;
    o.width = an.width;
    o.height = an.height;
    o.have_size = 1;
    render_scene sc;
    if (vv_render_scene_open(&sc, &o, "animate")) {
        vv_anim_free(&an);
        return 1;
    }
    vv_anim_resolve(&an, sc.lo, sc.hi);
    anim_run ar = {.an = &an, .sc = &sc, .base = sc.w};
    for (int i = 0; i < sc.w.volume_count; i++) {
        double lo[3], hi[3];
        vv_world_volume_box(&sc.w, i, lo, hi);
        for (int k = 0; k < 3; k++)
            ar.centre[i][k] = (lo[k] + hi[k]) / 2;
    }
    movie mv = {0};
    int rc = 0;
    if (png && mkdirs(o.out) != 0) {
        vv_log_error("animate: %s: cannot create its folder: %s", o.out, strerror(errno));
        rc = 1;
    }
    /* The movie is written as OUT.tmp and renamed when whole. */
    char mtmp[4200];
    snprintf(mtmp, sizeof mtmp, "%s.tmp", o.out);
    if (rc == 0 && mp4)
        rc = movie_open(&mv, mtmp, an.width, an.height, an.fps, ao.crf);
    uint8_t *rgb = malloc((size_t)an.width * an.height * 3);
    if (rc == 0 && rgb == NULL) {
        vv_log_error("animate: out of memory");
        rc = 1;
    }
    vv_progress pr;
    if (!ao.quiet) {
        vv_progress_begin(&pr, "animate", (uint64_t)(last - ao.first + 1));
        pr.unit = "frames";
    }
    double t0 = vv_now(), worst_err = 0;
    long rendered = 0, skipped = 0, unconverged = 0;
    char path[4200];
    for (long f = ao.first; rc == 0 && f <= last; f++) {
        if (png) {
            snprintf(path, sizeof path, o.out, (int)f);
            struct stat sb;
            if (ao.resume && stat(path, &sb) == 0 && S_ISREG(sb.st_mode)) {
                skipped++;
                continue;
            }
        }
        vv_world w;
        vv_view v;
        vv_anim_view(&an, (int)f, &v);
        v.ortho = sc.v.ortho;
        v.ortho_height = sc.v.ortho_height;
        if (frame_world(&ar, (int)f, &w, &err) != VV_OK ||
            vv_renderer_set_world(sc.r, &w, &err) != VV_OK) {
            vv_log_error("animate: %s: frame %ld: %s", file, f, err.msg);
            rc = 1;
            break;
        }
        vv_image img = {0};
        vv_frame_stats fs;
        if (vv_renderer_converge(sc.r, &v, &o.s, o.max_wait, &img, &fs, &err) != VV_OK) {
            vv_log_error("animate: frame %ld: %s", f, err.msg);
            rc = 1;
            break;
        }
        vv_print_failures(sc.r);
        unconverged += !fs.converged;
        worst_err = fs.pixel_error > worst_err ? fs.pixel_error : worst_err;
        if (png) {
            if (vv_image_write_png(&img, w.background, path, &err) != VV_OK) {
                vv_log_error("animate: %s", err.msg);
                rc = 1;
            }
        } else {
            vv_image_to_rgb8(&img, w.background, rgb);
            rc = movie_frame(&mv, mtmp, rgb);
        }
        vv_image_free(&img);
        rendered++;
        if (!ao.quiet)
            vv_progress_update(&pr, (uint64_t)(f - ao.first + 1));
    }
    if (!ao.quiet)
        vv_progress_end(&pr);
    if (mp4 && (mv.fmt || mv.enc)) {
        int crc = movie_close(&mv, mtmp, rc == 0);
        rc = rc ? rc : crc;
        if (rc == 0 && rename(mtmp, o.out) != 0) {
            vv_log_error("animate: %s: cannot rename to %s: %s", mtmp, o.out, strerror(errno));
            rc = 1;
        }
        if (rc)
            remove(mtmp);
    }
    double secs = vv_now() - t0;
    if (rc == 0 && !ao.quiet)
        fprintf(stderr,
                "animate: %s: %ld frame(s) of %dx%d at %d fps%s%s, %ld skipped (present), %.2f "
                "s (%.3f s a frame), %s, peak RSS %.1f MiB\n",
                o.out, rendered, an.width, an.height, an.fps, mp4 ? ", H.264 MP4" : "",
                "", skipped, secs, rendered ? secs / rendered : 0.0,
                unconverged ? "some frames not converged (--max-wait)" : "every frame converged",
                (double)vv_peak_rss_bytes() / 1048576.0);
    (void)worst_err;
    free(rgb);
    vv_tf_destroy(ar.tf);
    for (int i = 0; i < VV_MAX_VOLUMES; i++)
        vv_label_lut_destroy(ar.luts[i]);
    vv_render_scene_close(&sc);
    vv_anim_free(&an);
    return rc;
}
