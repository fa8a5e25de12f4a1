/* OpenGL 4.5 core through EGL with no window system: the context, the compute shader, the
 * 3D brick atlas and the per-frame buffers. EGL and GL errors are translated here. */
#define GL_GLEXT_PROTOTYPES
#include "render_private.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/gl.h>
#include <GL/glext.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The most ray-caster variants kept compiled (a session uses a handful). */
#define VARIANTS 32

struct vv__gl {
    EGLDisplay dpy;
    EGLContext ctx;
    /* Ray-caster variants compiled on first use, by their key (variant_key). */
    struct {
        int key;
        GLuint prog;
    } progs[VARIANTS];
    int nprogs;
    GLuint atlas, grad_atlas, label_atlas;
    GLuint lut_buf, ids_image;
    /* The label tables in lut_buf (VV_LABEL_IDS RGBA each), and their versions. */
    const vv_label_lut *lut_tables[VV_MAX_VOLUMES];
    uint64_t lut_versions[VV_MAX_VOLUMES];
    int nluts;
    int S;
    int slots[3];
    GLuint nodes_buf, fb_buf;
    GLuint nodes_tex; /* nodes_buf as a buffer texture of RGBA32I (five per node) */
    GLuint tf_tex;    /* each TF and its step rows: a 1D array texture, linear in x */
    float *tf_src;    /* the TFs last uploaded, VV_TF_SIZE RGBA each */
    float *tf_rows;   /* rows of one TF (vv__tf_step_rows) */
    int ntf, tf_layers;
    float tf_step;
    size_t fb_size;
    GLuint image;
    int iw, ih;
    /* The 4x2-pixel blocks the caster draws (block_list) and their buffer; the volumes of
     * each 16 x 16 tile (tile_lists). */
    GLuint blocks_buf, tiles_buf;
    uint32_t *tiles;
    size_t tiles_cap;
    uint32_t *blocks;
    uint8_t *block_mask;
    size_t blocks_cap;
    uint32_t *gblocks; /* the blocks regrouped by one_volume_groups() */
    size_t gblocks_cap;
    char renderer[256];
    int fail_uploads; /* tests: uploads still to fail (vv__gl_fail_uploads) */
    int label_channels; /* ids per voxel in the label atlas: 1 or 2 */
    int label_wide;     /* 32-bit ids (else 16-bit) */
    int lut_offset[VV_MAX_VOLUMES]; /* first entry of each uploaded table, in vec4 */
    int z_max;          /* layers of slots the atlas may grow to (slots[2]: those it has) */
    /* The per-volume records, cuts and surfaces. */
    GLuint vols_buf, cuts_buf, csg_buf;
    /* The world's meshes (render_mesh.c), uploaded when they change. */
    GLuint mesh_buf;
    uint64_t mesh_gen;
    int mesh_tri0, mesh_mat0, mesh_nodes;
    /* PARC: the face program, its box buffer, the near and far depth buffers. */
    GLuint parc_prog, parc_vao, parc_fbo, parc_boxes, parc_depth[2];
    int pw, ph;
    /* The ray tracer's shadow grids (R32F, the lights' grids stacked along z) and the tile
     * list of every volume (reflected rays). */
    GLuint shadow_tex;
    int shadow_dims[3];
    uint64_t shadow_key; /* what the grids were filled from (shadow_key()); 0: nothing */
    int all_first;
};

/* PARC faces: one instance per box, 36 vertices (6 faces of 2 triangles); faces not in the
 * box's mask collapse to a point outside the view. Depth is the world distance along the
 * pixel's ray over tmax, written per fragment, so that the ray caster reads ray distances. */
static const char parc_vs[] =
    "#version 450\n"
    "layout(std430, binding = 4) readonly buffer Boxes { vec4 bx[]; };\n"
    "uniform vec3 eye, right, up, fwd;\n"
    "uniform vec4 win;\n"
    "uniform int ortho;\n"
    "uniform float znear, zfar;\n"
    "uniform mat4 v2w;\n"
    "uniform mat3 nrm;\n"
    "out vec3 wpos;\n"
    "flat out vec3 wnormal;\n"
    "flat out int flag;\n"
    "const ivec2 quad[6] = ivec2[](ivec2(0, 0), ivec2(1, 0), ivec2(1, 1), ivec2(0, 0),\n"
    "                              ivec2(1, 1), ivec2(0, 1));\n"
    "void main() {\n"
    "    vec4 lo = bx[2 * gl_InstanceID], hi = bx[2 * gl_InstanceID + 1];\n"
    "    int f = gl_VertexID / 6, a = f >> 1, mask = int(lo.w);\n"
    "    ivec2 q = quad[gl_VertexID % 6];\n"
    "    vec3 t;\n"
    "    t[a] = float(f & 1);\n"
    "    t[(a + 1) % 3] = float(q.x);\n"
    "    t[(a + 2) % 3] = float(q.y);\n"
    "    vec3 p = (v2w * vec4(mix(lo.xyz, hi.xyz, t), 1.0)).xyz;\n"
    "    vec3 n = vec3(0.0);\n"
    "    n[a] = (f & 1) != 0 ? 1.0 : -1.0;\n"
    "    wpos = p;\n"
    "    wnormal = nrm * n;\n"
    "    flag = (mask >> 6) & 1;\n"
    "    if (((mask >> f) & 1) == 0) { gl_Position = vec4(2.0, 2.0, 2.0, 1.0); return; }\n"
    "    vec3 r = p - eye;\n"
    "    float xr = dot(r, right), yu = dot(r, up), zf = dot(r, fwd);\n"
    "    if (ortho != 0)\n"
    "        gl_Position = vec4((xr - win.z) / win.x, (yu - win.w) / win.y,\n"
    "                           2.0 * (zf - znear) / (zfar - znear) - 1.0, 1.0);\n"
    "    else\n"
    "        gl_Position = vec4((xr - win.z * zf) / win.x, (yu - win.w * zf) / win.y,\n"
    "                           ((zfar + znear) * zf - 2.0 * zfar * znear) / (zfar - znear), zf);\n"
    "}\n";

static const char parc_fs[] =
    "#version 450\n"
    "in vec3 wpos;\n"
    "flat in vec3 wnormal;\n"
    "flat in int flag;\n"
    "uniform vec3 eye, fwd;\n"
    "uniform int ortho, pass;\n"
    "uniform float inv_tmax;\n"
    "void main() {\n"
    "    vec3 n = wnormal;\n"
    "    vec3 r = wpos - eye;\n"
    "    bool front = ortho != 0 ? dot(n, fwd) < 0.0 : dot(n, r) < 0.0;\n"
    "    float t = ortho != 0 ? dot(r, fwd) : length(r);\n"
    "    float z;\n"
    "    if (pass == 0) {\n"
    "        if (front) z = t * inv_tmax;\n"
    "        else if (flag != 0) z = 0.0;\n"
    "        else discard;\n"
    "    } else {\n"
    "        if (front) discard;\n"
    "        z = t * inv_tmax;\n"
    "    }\n"
    "    gl_FragDepth = clamp(z, 0.0, 1.0);\n"
    "}\n";

static int egl_fail(vv_error *err, const char *what)
{
    return vv_error_set(err, VV_EUNSUPPORTED, (int)eglGetError(), "EGL: %s failed (0x%x)", what,
                        (unsigned)eglGetError());
}

static EGLDisplay open_display(int gpu_index, vv_error *err)
{
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_display =
        (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    if (gpu_index >= 0) {
        PFNEGLQUERYDEVICESEXTPROC query =
            (PFNEGLQUERYDEVICESEXTPROC)eglGetProcAddress("eglQueryDevicesEXT");
        EGLDeviceEXT devs[16];
        EGLint n = 0;
        if (query == NULL || get_display == NULL || !query(16, devs, &n)) {
            vv_error_set(err, VV_EUNSUPPORTED, 0, "EGL: this EGL cannot list devices (--gpu)");
            return EGL_NO_DISPLAY;
        }
        if (gpu_index >= n) {
            vv_error_set(err, VV_EINVAL, 0, "--gpu %d: EGL lists %d device(s)", gpu_index, n);
            return EGL_NO_DISPLAY;
        }
        return get_display(EGL_PLATFORM_DEVICE_EXT, devs[gpu_index], NULL);
    }
    EGLDisplay d = EGL_NO_DISPLAY;
    if (get_display)
        d = get_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
    if (d == EGL_NO_DISPLAY)
        d = eglGetDisplay(EGL_DEFAULT_DISPLAY);
    return d;
}

/* A row-major 3x4 affine as a row-major float 4x4 (upload with transpose). */
static void place_mat4(const double a[12], float m[16])
{
    for (int i = 0; i < 12; i++)
        m[i] = (float)a[i];
    m[12] = m[13] = m[14] = 0;
    m[15] = 1;
}

/* Compiles a shader from its source parts; what names it in the error. */
static int compile_shader(GLenum type, GLsizei n, const char *const *parts, const GLint *lens,
                          const char *what, GLuint *out, vv_error *err)
{
    GLuint sh = glCreateShader(type);
    glShaderSource(sh, n, parts, lens);
    glCompileShader(sh);
    GLint ok = 0;
    glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[4096] = "";
        glGetShaderInfoLog(sh, sizeof log, NULL, log);
        /* The first error line (warnings may come before it). */
        char *line = strstr(log, "error");
        while (line && line > log && line[-1] != '\n')
            line--;
        line = line ? line : log;
        line[strcspn(line, "\n")] = '\0';
        glDeleteShader(sh);
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "GL: %s does not compile: %s", what, line);
    }
    *out = sh;
    return VV_OK;
}

static int shader_of(GLenum type, const char *src, GLuint *out, vv_error *err)
{
    return compile_shader(type, 1, &src, NULL, "PARC shader", out, err);
}

static int parc_setup(vv__gl *g, int w, int h, vv_error *err)
{
    if (g->parc_prog == 0) {
        GLuint vs, fs;
        int rc = shader_of(GL_VERTEX_SHADER, parc_vs, &vs, err);
        if (rc != VV_OK)
            return rc;
        if ((rc = shader_of(GL_FRAGMENT_SHADER, parc_fs, &fs, err)) != VV_OK) {
            glDeleteShader(vs);
            return rc;
        }
        g->parc_prog = glCreateProgram();
        glAttachShader(g->parc_prog, vs);
        glAttachShader(g->parc_prog, fs);
        glLinkProgram(g->parc_prog);
        glDeleteShader(vs);
        glDeleteShader(fs);
        GLint ok = 0;
        glGetProgramiv(g->parc_prog, GL_LINK_STATUS, &ok);
        if (!ok)
            return vv_error_set(err, VV_EUNSUPPORTED, 0, "GL: PARC program does not link");
        glGenVertexArrays(1, &g->parc_vao);
        glGenFramebuffers(1, &g->parc_fbo);
        glGenBuffers(1, &g->parc_boxes);
    }
    if (g->parc_depth[0] == 0 || g->pw != w || g->ph != h) {
        if (g->parc_depth[0])
            glDeleteTextures(2, g->parc_depth);
        glGenTextures(2, g->parc_depth);
        for (int i = 0; i < 2; i++) {
            glBindTexture(GL_TEXTURE_2D, g->parc_depth[i]);
            glTexStorage2D(GL_TEXTURE_2D, 1, GL_DEPTH_COMPONENT32F, w, h);
            glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
            glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
            glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_MODE, GL_NONE);
        }
        g->pw = w;
        g->ph = h;
    }
    return VV_OK;
}

int vv__gl_parc(vv__gl *g, const vv__cam *c, const vv__parc_set *sets, int nsets, float tmax,
                double *ms, vv_error *err)
{
    int rc = parc_setup(g, c->width, c->height, err);
    if (rc != VV_OK)
        return rc;
    glFinish();
    double t0 = vv_now();
    GLuint p = g->parc_prog;
    glUseProgram(p);
    glBindVertexArray(g->parc_vao);
    glBindFramebuffer(GL_FRAMEBUFFER, g->parc_fbo);
    glViewport(0, 0, c->width, c->height);
    glDrawBuffer(GL_NONE);
    glReadBuffer(GL_NONE);
    glDisable(GL_CULL_FACE);
    glEnable(GL_DEPTH_TEST);
    glDepthMask(GL_TRUE);
    glUniform3fv(glGetUniformLocation(p, "eye"), 1, c->eye);
    glUniform3fv(glGetUniformLocation(p, "right"), 1, c->right);
    glUniform3fv(glGetUniformLocation(p, "up"), 1, c->up);
    glUniform3fv(glGetUniformLocation(p, "fwd"), 1, c->fwd);
    glUniform4fv(glGetUniformLocation(p, "win"), 1, c->win);
    glUniform1i(glGetUniformLocation(p, "ortho"), c->ortho);
    /* Perspective: a near plane well inside the boxes' margin (an eye closer than that to a
     * box counts as inside it); orthographic rays start on the eye plane, so faces behind it
     * are kept and clamp to depth 0. */
    float znear = c->ortho ? -tmax : tmax * 1e-6f, zfar = tmax;
    glUniform1f(glGetUniformLocation(p, "znear"), znear);
    glUniform1f(glGetUniformLocation(p, "zfar"), zfar);
    glUniform1f(glGetUniformLocation(p, "inv_tmax"), 1.0f / tmax);
    /* Every set into the same buffers: the closest near and the farthest far win. */
    for (int pass = 0; pass < 2; pass++) {
        glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D,
                               g->parc_depth[pass], 0);
        glClearDepth(pass == 0 ? 1.0 : 0.0);
        glClear(GL_DEPTH_BUFFER_BIT);
        glDepthFunc(pass == 0 ? GL_LESS : GL_GREATER);
        glUniform1i(glGetUniformLocation(p, "pass"), pass);
        for (int k = 0; k < nsets; k++) {
            const vv__parc_set *ps = &sets[k];
            if (ps->nboxes <= 0)
                continue;
            /* Boxes are in voxel coordinates: placed by v2w, normals by the inverse
             * transpose. */
            float v2w[16], nrm[9];
            place_mat4(ps->place->v2w, v2w);
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    nrm[3 * i + j] = (float)ps->place->w2v[4 * j + i];
            glUniformMatrix4fv(glGetUniformLocation(p, "v2w"), 1, GL_TRUE, v2w);
            glUniformMatrix3fv(glGetUniformLocation(p, "nrm"), 1, GL_TRUE, nrm);
            glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->parc_boxes);
            glBufferData(GL_SHADER_STORAGE_BUFFER,
                         (GLsizeiptr)((size_t)ps->nboxes * 8 * sizeof(float)), ps->boxes,
                         GL_STREAM_DRAW);
            glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 4, g->parc_boxes);
            glDrawArraysInstanced(GL_TRIANGLES, 0, 36, ps->nboxes);
        }
    }
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    glDisable(GL_DEPTH_TEST);
    glFinish();
    if (ms)
        *ms = (vv_now() - t0) * 1e3;
    GLenum e = glGetError();
    if (e != GL_NO_ERROR)
        return vv_error_set(err, VV_EIO, (int)e, "GL: error 0x%x while drawing PARC faces", e);
    return VV_OK;
}

/* A compute program from a shader source whose first line is #version: the defines and the
 * shared part (raycast_common.glsl) go right after that line. */
static int compute_program(const char *src, const char *defs, GLuint *out, vv_error *err)
{
    const char *nl = strchr(src, '\n');
    const char *parts[4] = {src, defs, vv__raycast_common_glsl, nl ? nl + 1 : ""};
    GLint lens[4] = {nl ? (GLint)(nl - src) : (GLint)strlen(src), -1, -1, -1};
    GLuint sh;
    int rc = compile_shader(GL_COMPUTE_SHADER, 4, parts, lens, "ray caster", &sh, err);
    if (rc != VV_OK)
        return rc;
    GLint ok = 0;
    GLuint prog = glCreateProgram();
    glAttachShader(prog, sh);
    glLinkProgram(prog);
    glDeleteShader(sh);
    glGetProgramiv(prog, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[1024] = "";
        glGetProgramInfoLog(prog, sizeof log, NULL, log);
        log[strcspn(log, "\n")] = '\0';
        glDeleteProgram(prog);
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "GL: ray caster does not link: %s", log);
    }
    *out = prog;
    return VV_OK;
}

/* The compile-time choices of raycast.comp.glsl: on llvmpipe every branch a lane could take
 * costs every lane, so each choice that is fixed for a frame is a define. */
typedef struct variant {
    int mode;     /* 0 dvr, 1 mip, 2 iso, 3 boundary */
    int shading;  /* 0 no volume shades, 1 some, 2 all */
    int labels;   /* vv_label_mode, 0..5 */
    int cuts;     /* 0, 1 */
    int grad;     /* 0 central differences; 1 stored gradients at level 0, none on coarser
                   * data; 2 stored at level 0, central differences on coarser data */
    int spec_int; /* 1: every specular exponent is whole, 0..255 */
    int nvol1;    /* a world of one volume and no surfaces */
    int wsurf;    /* the world has surfaces */
    int lab_all;  /* every volume draws the label mode */
    int wmesh;    /* the world has meshes */
    int trace;    /* the ray tracer: every light, shadows, reflections */
    int shadow;   /* the shadow grid's pass instead of the caster */
    int trim;     /* volumes drop the empty ends of their boxes along each ray */
    int one_vol;  /* nvol1: the volume the rays meet (a uniform, not part of the key) */
} variant;

static int variant_key(const variant *v)
{
    return v->mode | v->labels << 2 | v->cuts << 5 | v->grad << 6 | v->spec_int << 8 |
           v->nvol1 << 9 | v->wsurf << 10 | v->shading << 11 | v->lab_all << 13 |
           v->wmesh << 14 | v->trace << 15 | v->shadow << 16 | v->trim << 17;
}

/* The program of a variant, compiled on first use; when the cache is full the oldest goes. */
static int variant_program(vv__gl *g, const variant *v, GLuint *out, vv_error *err)
{
    int key = variant_key(v);
    for (int i = 0; i < g->nprogs; i++)
        if (g->progs[i].key == key) {
            *out = g->progs[i].prog;
            return VV_OK;
        }
    char defs[352];
    snprintf(defs, sizeof defs,
             "\n#define MODE %d\n#define SHADING %d\n#define LABELS %d\n#define CUTS %d\n"
             "#define GRAD %d\n#define SPEC_INT %d\n#define NVOL1 %d\n#define WSURF %d\n"
             "#define LAB_ALL %d\n#define WMESH %d\n#define TRACE %d\n#define SHADOW_PASS %d\n"
             "#define TRIM %d\n#define VV_MAX_VOLUMES %d\n",
             v->mode, v->shading, v->labels, v->cuts, v->grad, v->spec_int, v->nvol1, v->wsurf,
             v->lab_all, v->wmesh, v->trace, v->shadow, v->trim, VV_MAX_VOLUMES);
    GLuint prog = 0;
    int rc = compute_program(vv__raycast_glsl, defs, &prog, err);
    if (rc != VV_OK)
        return rc;
    if (g->nprogs == VARIANTS) {
        glDeleteProgram(g->progs[0].prog);
        memmove(g->progs, g->progs + 1, (VARIANTS - 1) * sizeof g->progs[0]);
        g->nprogs--;
    }
    g->progs[g->nprogs].key = key;
    g->progs[g->nprogs].prog = prog;
    g->nprogs++;
    *out = prog;
    return VV_OK;
}

int vv__gl_create(vv__gl **out, int gpu_index, vv_error *err)
{
    *out = NULL;
    vv__gl *g = calloc(1, sizeof *g);
    if (g == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    g->dpy = open_display(gpu_index, err);
    if (g->dpy == EGL_NO_DISPLAY) {
        free(g);
        return err && err->code ? err->code : egl_fail(err, "eglGetDisplay");
    }
    EGLint major, minor;
    if (!eglInitialize(g->dpy, &major, &minor)) {
        free(g);
        return egl_fail(err, "eglInitialize");
    }
    if (!eglBindAPI(EGL_OPENGL_API)) {
        eglTerminate(g->dpy);
        free(g);
        return egl_fail(err, "eglBindAPI(OpenGL)");
    }
    const EGLint ca[] = {EGL_CONTEXT_MAJOR_VERSION,
                         4,
                         EGL_CONTEXT_MINOR_VERSION,
                         5,
                         EGL_CONTEXT_OPENGL_PROFILE_MASK,
                         EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                         EGL_NONE};
    g->ctx = eglCreateContext(g->dpy, EGL_NO_CONFIG_KHR, EGL_NO_CONTEXT, ca);
    if (g->ctx == EGL_NO_CONTEXT) {
        eglTerminate(g->dpy);
        free(g);
        return egl_fail(err, "creating an OpenGL 4.5 core context");
    }
    if (!eglMakeCurrent(g->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, g->ctx)) {
        vv__gl_destroy(g);
        return egl_fail(err, "eglMakeCurrent (surfaceless)");
    }
    snprintf(g->renderer, sizeof g->renderer, "%s", (const char *)glGetString(GL_RENDERER));
    GLuint first;
    int rc = variant_program(g, &(variant){.shading = 1, .spec_int = 1}, &first, err);
    if (rc != VV_OK) {
        vv__gl_destroy(g);
        return rc;
    }
    glGenBuffers(1, &g->nodes_buf);
    glGenBuffers(1, &g->fb_buf);
    glGenBuffers(1, &g->lut_buf);
    g->nluts = -1;
    glGenBuffers(1, &g->blocks_buf);
    *out = g;
    return VV_OK;
}

void vv__gl_current(vv__gl *g)
{
    if (eglGetCurrentContext() != g->ctx)
        eglMakeCurrent(g->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, g->ctx);
}

void vv__gl_destroy(vv__gl *g)
{
    if (g == NULL)
        return;
    if (g->ctx != EGL_NO_CONTEXT && g->ctx) {
        vv__gl_current(g);
        for (int i = 0; i < g->nprogs; i++)
            glDeleteProgram(g->progs[i].prog);
        if (g->label_atlas)
            glDeleteTextures(1, &g->label_atlas);
        if (g->ids_image)
            glDeleteTextures(1, &g->ids_image);
        if (g->atlas)
            glDeleteTextures(1, &g->atlas);
        if (g->grad_atlas)
            glDeleteTextures(1, &g->grad_atlas);
        if (g->image)
            glDeleteTextures(1, &g->image);
        if (g->nodes_tex)
            glDeleteTextures(1, &g->nodes_tex);
        if (g->tf_tex)
            glDeleteTextures(1, &g->tf_tex);
        if (g->shadow_tex)
            glDeleteTextures(1, &g->shadow_tex);
        if (g->vols_buf) {
            GLuint wb[5] = {g->vols_buf, g->cuts_buf, g->csg_buf, g->tiles_buf, g->mesh_buf};
            glDeleteBuffers(g->mesh_buf ? 5 : 4, wb);
        }
        if (g->parc_prog) {
            glDeleteProgram(g->parc_prog);
            glDeleteVertexArrays(1, &g->parc_vao);
            glDeleteFramebuffers(1, &g->parc_fbo);
            glDeleteBuffers(1, &g->parc_boxes);
        }
        if (g->parc_depth[0])
            glDeleteTextures(2, g->parc_depth);
        GLuint bufs[4] = {g->nodes_buf, g->fb_buf, g->lut_buf, g->blocks_buf};
        glDeleteBuffers(4, bufs);
        eglMakeCurrent(g->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
        eglDestroyContext(g->dpy, g->ctx);
    }
    /* The display is not terminated: an EGL display is one per process and stays for its
     * life (the next renderer initialises it again at no cost), and terminating Mesa's
     * unloads its driver, which leaves what llvmpipe's rasteriser allocated unreachable
     * (LeakSanitizer reports it from an unloaded module). The context and every object of
     * ours are destroyed above. */
    free(g->tf_rows);
    free(g->tf_src);
    free(g->tiles);
    free(g->blocks);
    free(g->block_mask);
    free(g->gblocks);
    free(g);
}

void vv__gl_atlas_slots(const vv__gl *g, int slots[3])
{
    memcpy(slots, g->slots, sizeof g->slots);
}

const char *vv__gl_renderer(const vv__gl *g)
{
    return g->renderer;
}

/* Trilinear filtering, clamped: the bound 3D texture's sampling state. */
static void linear_clamped(void)
{
    glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
    glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_WRAP_R, GL_CLAMP_TO_EDGE);
}

/* A 3D texture of the atlas's layout with z_slots layers of slots, in format fmt, filtered
 * linearly or not; the GL error, GL_NO_ERROR when it was made. */
static GLenum atlas_texture(vv__gl *g, GLuint *tex, GLenum fmt, int linear, int z_slots)
{
    glGenTextures(1, tex);
    glBindTexture(GL_TEXTURE_3D, *tex);
    glTexStorage3D(GL_TEXTURE_3D, 1, fmt, g->slots[0] * g->S, g->slots[1] * g->S,
                   z_slots * g->S);
    if (linear) {
        linear_clamped();
    } else {
        glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
        glTexParameteri(GL_TEXTURE_3D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    }
    return glGetError();
}

int vv__gl_atlas(vv__gl *g, int S, uint64_t budget, uint64_t need, int initial, int *slots,
                 vv_error *err)
{
    GLint max3d = 0;
    glGetIntegerv(GL_MAX_3D_TEXTURE_SIZE, &max3d);
    int per_axis = max3d / S;
    /* The atlas is always 16-bit: llvmpipe filters 8-bit textures in 8-bit fixed point, which
     * shows as banding against the reference; the loader widens u8 bricks (v * 257 is
     * v / 255 exactly in unorm16). */
    uint64_t slot_bytes = (uint64_t)S * S * S * 2u;
    uint64_t cap = budget / slot_bytes;
    if (cap < 8)
        return vv_error_set(err, VV_EBUDGET, 0,
                            "--gpu-cache of %llu bytes holds fewer than 8 bricks",
                            (unsigned long long)budget);
    uint64_t max_slots = (uint64_t)per_axis * per_axis * per_axis;
    cap = cap < max_slots ? cap : max_slots;
    uint64_t want = need < cap ? need : cap;
    want = want < 8 ? 8 : want;
    /* The arrangement of the fewest slots that hold `want` within `cap` (the texture is made
     * in host memory on llvmpipe and cleared there: no slot more than needed), the most
     * nearly cubic of those. */
    int sx = 0, sy = 0, sz = 0;
    uint64_t best = UINT64_MAX;
    int best_spread = INT32_MAX;
    for (int z = 1; z <= per_axis; z++)
        for (int y = z; y <= per_axis; y++) {
            uint64_t yz = (uint64_t)y * z;
            uint64_t x = (want + yz - 1) / yz;
            if (x < (uint64_t)y)
                break; /* x >= y >= z: later y only give flatter boxes of as many slots */
            if (x > (uint64_t)per_axis || x * yz > cap)
                continue;
            int spread = (int)x - z;
            if (x * yz < best || (x * yz == best && spread < best_spread)) {
                best = x * yz;
                best_spread = spread;
                sx = (int)x;
                sy = y;
                sz = z;
            }
        }
    if (best == UINT64_MAX) {
        /* None rounds up within the budget: the most nearly cubic box below it. */
        sx = 1;
        while ((uint64_t)(sx + 1) * (sx + 1) * (sx + 1) <= cap && sx + 1 <= per_axis)
            sx++;
        sy = sz = sx;
        if ((uint64_t)(sx + 1) * sy * sz <= cap && sx + 1 <= per_axis)
            sx++;
        if ((uint64_t)sx * (sy + 1) * sz <= cap && sy + 1 <= per_axis)
            sy++;
    }
    g->S = S;
    g->slots[0] = sx;
    g->slots[1] = sy;
    /* Only the layers of slots that initial needs are made now; the atlas grows along z
     * (vv__gl_atlas_grow), which keeps every slot's coordinates. */
    int z0 = initial > 0 ? (initial + sx * sy - 1) / (sx * sy) : sz;
    g->slots[2] = z0 < 1 ? 1 : z0 > sz ? sz : z0;
    g->z_max = sz;
    GLenum e = atlas_texture(g, &g->atlas, GL_R16, 1, g->slots[2]);
    if (e != GL_NO_ERROR)
        return vv_error_set(err, VV_ENOMEM, (int)e, "GL: cannot allocate a %dx%dx%d brick atlas "
                            "(error 0x%x)", sx * S, sy * S, g->slots[2] * S, e);
    *slots = sx * sy * sz;
    return VV_OK;
}

int vv__gl_atlas_allocated(const vv__gl *g)
{
    return g->slots[0] * g->slots[1] * g->slots[2];
}

/* The label atlas's format: one or two u16 (u32 with wide ids) ids per voxel. */
static GLenum label_format(const vv__gl *g)
{
    if (g->label_wide)
        return g->label_channels > 1 ? GL_RG32UI : GL_R32UI;
    return g->label_channels > 1 ? GL_RG16UI : GL_R16UI;
}

int vv__gl_atlas_grow(vv__gl *g, int slots, vv_error *err)
{
    int layer = g->slots[0] * g->slots[1], z = g->slots[2];
    if (slots <= layer * z || z >= g->z_max)
        return VV_OK;
    int nz = (slots + layer - 1) / layer;
    nz = nz < g->z_max ? nz : g->z_max;
    struct {
        GLuint *tex;
        GLenum fmt;
        int linear;
    } t[3] = {{&g->atlas, GL_R16, 1},
              {&g->grad_atlas, GL_RGBA8, 1},
              {&g->label_atlas, label_format(g), 0}};
    for (int i = 0; i < 3; i++) {
        if (*t[i].tex == 0)
            continue;
        GLuint nt = 0;
        GLenum e = atlas_texture(g, &nt, t[i].fmt, t[i].linear, nz);
        if (e == GL_NO_ERROR) {
            glCopyImageSubData(*t[i].tex, GL_TEXTURE_3D, 0, 0, 0, 0, nt, GL_TEXTURE_3D, 0, 0, 0,
                               0, g->slots[0] * g->S, g->slots[1] * g->S, z * g->S);
            e = glGetError();
        }
        if (e != GL_NO_ERROR) {
            /* The old texture stays: the atlas keeps its size and contents. */
            glDeleteTextures(1, &nt);
            return vv_error_set(err, VV_EGPU, (int)e,
                                "GL: cannot grow the brick atlas to %d slots (error 0x%x)",
                                nz * layer, e);
        }
        glDeleteTextures(1, t[i].tex);
        *t[i].tex = nt;
    }
    g->slots[2] = nz;
    return VV_OK;
}

/* Another channel of the same slots, in format fmt. */
static int channel_atlas(vv__gl *g, GLuint *tex, GLenum fmt, int linear, const char *what,
                         vv_error *err)
{
    GLenum e = atlas_texture(g, tex, fmt, linear, g->slots[2]);
    if (e != GL_NO_ERROR)
        return vv_error_set(err, VV_ENOMEM, (int)e, "GL: cannot allocate the %s atlas "
                            "(error 0x%x)", what, e);
    return VV_OK;
}

/* One brick of S^3 texels into its slot of the atlas tex; the GL error, GL_NO_ERROR when it
 * went in. */
static GLenum slot_upload(vv__gl *g, GLuint tex, int slot, GLenum format, GLenum type,
                          const void *texels)
{
    int x = slot % g->slots[0], y = (slot / g->slots[0]) % g->slots[1];
    int z = slot / (g->slots[0] * g->slots[1]);
    glBindTexture(GL_TEXTURE_3D, tex);
    glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
    glTexSubImage3D(GL_TEXTURE_3D, 0, x * g->S, y * g->S, z * g->S, g->S, g->S, g->S, format,
                    type, texels);
    GLenum e = glGetError();
    if (e == GL_NO_ERROR && g->fail_uploads > 0) {
        g->fail_uploads--;
        e = GL_OUT_OF_MEMORY;
    }
    return e;
}

int vv__gl_gradient_atlas(vv__gl *g, vv_error *err)
{
    return channel_atlas(g, &g->grad_atlas, GL_RGBA8, 1, "gradient", err);
}

int vv__gl_label_atlas(vv__gl *g, int n, int wide, vv_error *err)
{
    g->label_channels = n;
    g->label_wide = wide;
    return channel_atlas(g, &g->label_atlas, label_format(g), 0, "label", err);
}

void vv__gl_fail_uploads(vv__gl *g, int n)
{
    g->fail_uploads = n;
}

int vv__gl_upload(vv__gl *g, int slot, const uint16_t *scalar, const void *pairs,
                  const uint32_t *gradient, vv_error *err)
{
    GLenum e = slot_upload(g, g->atlas, slot, GL_RED, GL_UNSIGNED_SHORT, scalar);
    const char *what = "values";
    if (e == GL_NO_ERROR && pairs && g->label_atlas) {
        e = slot_upload(g, g->label_atlas, slot,
                        g->label_channels > 1 ? GL_RG_INTEGER : GL_RED_INTEGER,
                        g->label_wide ? GL_UNSIGNED_INT : GL_UNSIGNED_SHORT, pairs);
        what = "labels";
    }
    if (e == GL_NO_ERROR && gradient && g->grad_atlas) {
        /* Packed x | y << 8 | z << 16 | m << 24 is R, G, B, A in little-endian bytes. */
        e = slot_upload(g, g->grad_atlas, slot, GL_RGBA, GL_UNSIGNED_INT_8_8_8_8_REV, gradient);
        what = "gradients";
    }
    if (e != GL_NO_ERROR)
        return vv_error_set(err, VV_EGPU, (int)e,
                            "GL: the %s of a brick could not go into atlas slot %d (error 0x%x)",
                            what, slot, e);
    return VV_OK;
}

static void u3(GLuint p, const char *n, const float v[3])
{
    glUniform3f(glGetUniformLocation(p, n), v[0], v[1], v[2]);
}

static void u1f(GLuint p, const char *n, float v)
{
    glUniform1f(glGetUniformLocation(p, n), v);
}

static void u1i(GLuint p, const char *n, int v)
{
    glUniform1i(glGetUniformLocation(p, n), v);
}

/* The output images at the camera's size. */
static void image_setup(vv__gl *g, int w, int h)
{
    if (g->image != 0 && g->iw == w && g->ih == h)
        return;
    if (g->image)
        glDeleteTextures(1, &g->image);
    glGenTextures(1, &g->image);
    glBindTexture(GL_TEXTURE_2D, g->image);
    glTexStorage2D(GL_TEXTURE_2D, 1, GL_RGBA32F, w, h);
    if (g->ids_image)
        glDeleteTextures(1, &g->ids_image);
    glGenTextures(1, &g->ids_image);
    glBindTexture(GL_TEXTURE_2D, g->ids_image);
    glTexStorage2D(GL_TEXTURE_2D, 1, GL_RG32UI, w, h);
    g->iw = w;
    g->ih = h;
}

/* The feedback buffer: a frame number per brick id and the sample counter after them. */
static size_t feedback_setup(vv__gl *g, uint32_t total_bricks)
{
    size_t fb_bytes = ((size_t)total_bricks + 1) * sizeof(uint32_t);
    if (g->fb_size != fb_bytes) {
        glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->fb_buf);
        glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)fb_bytes, NULL, GL_DYNAMIC_READ);
        uint32_t zero = 0;
        glClearBufferData(GL_SHADER_STORAGE_BUFFER, GL_R32UI, GL_RED_INTEGER, GL_UNSIGNED_INT,
                          &zero);
        g->fb_size = fb_bytes;
    }
    return fb_bytes;
}

static void set_camera(GLuint p, const vv__cam *c)
{
    u3(p, "cam_eye", c->eye);
    u3(p, "cam_right", c->right);
    u3(p, "cam_up", c->up);
    u3(p, "cam_fwd", c->fwd);
    u3(p, "cam_center", c->center);
    u1i(p, "cam_type", c->type);
    glUniform4fv(glGetUniformLocation(p, "cam_win"), 1, c->win);
    glUniform4fv(glGetUniformLocation(p, "cam_hpo"), 1, c->hpo);
    glUniform3f(glGetUniformLocation(p, "cam_hpo_half"), c->hpo_half[0], c->hpo_half[1],
                c->hpo_mm);
    glUniform2i(glGetUniformLocation(p, "image_size"), c->width, c->height);
}

/* The working-set nodes into nodes_buf, readable as the buffer texture on texture unit 5. */
static void nodes_upload(vv__gl *g, const vv__wsnode *nodes, int nnodes)
{
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->nodes_buf);
    glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)((size_t)nnodes * sizeof(vv__wsnode)),
                 nodes, GL_STREAM_DRAW);
    if (g->nodes_tex == 0)
        glGenTextures(1, &g->nodes_tex);
    glActiveTexture(GL_TEXTURE5);
    glBindTexture(GL_TEXTURE_BUFFER, g->nodes_tex);
    glTexBuffer(GL_TEXTURE_BUFFER, GL_RGBA32I, g->nodes_buf);
    glActiveTexture(GL_TEXTURE0);
}

/* Layers of tf_tex per TF: the table and its step rows. */
#define TF_LAYERS (VV_TF_LEVEL_ROWS + 1)

/* The frame's TFs and their step rows into tf_tex on texture unit 6 (a filtered fetch there
 * costs a fraction of two storage-buffer reads and a lerp on llvmpipe): the k-th distinct
 * table from layer k * TF_LAYERS, whose first layer first[i] receives for volume i. Rows are
 * computed again only for a table that changed, or all of them when the step did. */
static int tf_upload(vv__gl *g, const vv__gl_frame *f, int *first, vv_error *err)
{
    size_t row = (size_t)VV_TF_SIZE * 4;
    const float *uniq[VV_MAX_VOLUMES];
    int n = 0;
    for (int i = 0; i < f->nvol; i++) {
        const float *t = f->vols[i].tf_table;
        int j = 0;
        while (j < n && uniq[j] != t && memcmp(uniq[j], t, row * sizeof *t) != 0)
            j++;
        if (j == n)
            uniq[n++] = t;
        first[i] = j * TF_LAYERS;
    }
    GLint max_layers = 0;
    glGetIntegerv(GL_MAX_ARRAY_TEXTURE_LAYERS, &max_layers);
    if (n * TF_LAYERS > max_layers)
        return vv_error_set(err, VV_EUNSUPPORTED, 0,
                            "the volumes have %d different transfer functions; the GPU takes "
                            "%d", n, (int)max_layers / TF_LAYERS);
    float step = f->vols[0].sh.step;
    if (g->tf_rows == NULL && (g->tf_rows = malloc(TF_LAYERS * row * sizeof *g->tf_rows)) == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    if (n > g->ntf) {
        float *src = realloc(g->tf_src, (size_t)n * row * sizeof *src);
        if (src == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        g->tf_src = src;
    }
    glActiveTexture(GL_TEXTURE6);
    int fresh = 0;
    if (g->tf_tex == 0 || g->tf_layers < n * TF_LAYERS) {
        if (g->tf_tex)
            glDeleteTextures(1, &g->tf_tex);
        glGenTextures(1, &g->tf_tex);
        glBindTexture(GL_TEXTURE_1D_ARRAY, g->tf_tex);
        g->tf_layers = n * TF_LAYERS;
        glTexStorage2D(GL_TEXTURE_1D_ARRAY, 1, GL_RGBA32F, VV_TF_SIZE, g->tf_layers);
        glTexParameteri(GL_TEXTURE_1D_ARRAY, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
        glTexParameteri(GL_TEXTURE_1D_ARRAY, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
        glTexParameteri(GL_TEXTURE_1D_ARRAY, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
        fresh = 1;
    }
    glBindTexture(GL_TEXTURE_1D_ARRAY, g->tf_tex);
    glPixelStorei(GL_UNPACK_ALIGNMENT, 4);
    for (int k = 0; k < n; k++) {
        float *src = g->tf_src + (size_t)k * row;
        if (!fresh && k < g->ntf && g->tf_step == step &&
            memcmp(src, uniq[k], row * sizeof *src) == 0)
            continue;
        vv__tf_step_rows(uniq[k], step, VV_TF_LEVEL_ROWS, g->tf_rows);
        glTexSubImage2D(GL_TEXTURE_1D_ARRAY, 0, 0, k * TF_LAYERS, VV_TF_SIZE, TF_LAYERS, GL_RGBA,
                        GL_FLOAT, g->tf_rows);
        memcpy(src, uniq[k], row * sizeof *src);
    }
    g->ntf = n;
    g->tf_step = step;
    glActiveTexture(GL_TEXTURE0);
    return VV_OK;
}

/* The label tables of the volumes that draw labels into lut_buf (binding 3), each distinct
 * table once (its dense part, then its spans), uploaded again when one changed; offset[i]
 * receives the first entry (vec4) of volume i's table (0 for none). */
static void lut_upload(vv__gl *g, const vv__gl_frame *f, int *offset)
{
    const vv_label_lut *uniq[VV_MAX_VOLUMES];
    uint64_t ver[VV_MAX_VOLUMES];
    int n = 0;
    for (int i = 0; i < f->nvol; i++) {
        const vv_label_lut *t = f->vols[i].label_lut;
        offset[i] = 0;
        if (t == NULL)
            continue;
        int j = 0;
        while (j < n && uniq[j] != t)
            j++;
        if (j == n) {
            uniq[n] = t;
            ver[n++] = vv__label_lut_version(t);
        }
        offset[i] = j; /* an index for now */
    }
    int same = n == g->nluts;
    for (int k = 0; k < n && same; k++)
        same = g->lut_tables[k] == uniq[k] && g->lut_versions[k] == ver[k];
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->lut_buf);
    if (!same && n > 0) {
        const size_t dense = (size_t)VV_LABEL_IDS * 4;
        size_t total = 0, floats[VV_MAX_VOLUMES];
        for (int k = 0; k < n; k++) {
            vv__label_lut_spans(uniq[k], &floats[k]);
            g->lut_offset[k] = (int)(total / 4);
            total += dense + floats[k];
        }
        glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)(total * sizeof(float)), NULL,
                     GL_STATIC_DRAW);
        for (int k = 0; k < n; k++) {
            size_t nf, at = (size_t)g->lut_offset[k] * 4 * sizeof(float);
            const float *sp = vv__label_lut_spans(uniq[k], &nf);
            glBufferSubData(GL_SHADER_STORAGE_BUFFER, (GLintptr)at,
                            (GLsizeiptr)(dense * sizeof(float)), vv_label_lut_table(uniq[k]));
            glBufferSubData(GL_SHADER_STORAGE_BUFFER, (GLintptr)(at + dense * sizeof(float)),
                            (GLsizeiptr)(nf * sizeof(float)), sp);
            g->lut_tables[k] = uniq[k];
            g->lut_versions[k] = ver[k];
        }
        g->nluts = n;
    } else if (!same) {
        float none[4] = {0, 0, 0, 0};
        glBufferData(GL_SHADER_STORAGE_BUFFER, sizeof none, none, GL_STATIC_DRAW);
        g->nluts = 0;
    }
    for (int i = 0; i < f->nvol; i++)
        offset[i] = f->vols[i].label_lut ? g->lut_offset[offset[i]] : 0;
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 3, g->lut_buf);
}

/* Runs the bound program in gx x gy work groups (the sample counter reset first when asked),
 * and waits. */
static void dispatch(vv__gl *g, GLuint gx, GLuint gy, size_t fb_bytes, int reset,
                     double *gpu_ms)
{
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->fb_buf);
    uint32_t zero = 0;
    if (reset)
        glBufferSubData(GL_SHADER_STORAGE_BUFFER, (GLintptr)(fb_bytes - sizeof zero),
                        sizeof zero, &zero);
    double t0 = vv_now();
    if (gx > 0 && gy > 0)
        glDispatchCompute(gx, gy, 1);
    glMemoryBarrier(GL_TEXTURE_UPDATE_BARRIER_BIT | GL_BUFFER_UPDATE_BARRIER_BIT);
    glFinish();
    if (gpu_ms)
        *gpu_ms = (vv_now() - t0) * 1e3;
}

/* Reads back what the last dispatch wrote: the image, the outline ids, the feedback (each
 * when asked for). */
static int read_back(vv__gl *g, size_t fb_bytes, float *rgba_out, uint32_t *ids_out,
                     uint32_t *feedback, vv_error *err)
{
    if (rgba_out) {
        glBindTexture(GL_TEXTURE_2D, g->image);
        glGetTexImage(GL_TEXTURE_2D, 0, GL_RGBA, GL_FLOAT, rgba_out);
    }
    if (ids_out) {
        glBindTexture(GL_TEXTURE_2D, g->ids_image);
        glGetTexImage(GL_TEXTURE_2D, 0, GL_RG_INTEGER, GL_UNSIGNED_INT, ids_out);
        /* The shader names a table by its offset in the buffer; the caller by its index. */
        for (size_t i = 0; i < (size_t)g->iw * g->ih; i++) {
            uint32_t *q = ids_out + 2 * i;
            if (q[0] < VV_OUTLINE_TABLE)
                continue;
            int k = 0;
            while (k < g->nluts && (uint32_t)g->lut_offset[k] != q[0] - VV_OUTLINE_TABLE)
                k++;
            q[0] = k < g->nluts ? VV_OUTLINE_TABLE + (uint32_t)k : VV_OUTLINE_NONE;
        }
    }
    if (feedback) {
        glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->fb_buf);
        glGetBufferSubData(GL_SHADER_STORAGE_BUFFER, 0, (GLsizeiptr)fb_bytes, feedback);
    }
    GLenum e = glGetError();
    if (e != GL_NO_ERROR)
        return vv_error_set(err, VV_EGPU, (int)e, "GL: error 0x%x while rendering%s", e,
                            e == 0x0507 ? " (the context was lost)" : "");
    return VV_OK;
}

/* Binds the PARC depth buffers (units 3 and 4) when the frame asks for PARC and they were
 * drawn for this image size, and the atlas (unit 0, left active); returns whether PARC is on. */
static int bind_parc_atlas(vv__gl *g, const vv__cam *c, int want)
{
    int parc = want && g->parc_depth[0] && g->pw == c->width && g->ph == c->height;
    if (parc) {
        glActiveTexture(GL_TEXTURE3);
        glBindTexture(GL_TEXTURE_2D, g->parc_depth[0]);
        glActiveTexture(GL_TEXTURE4);
        glBindTexture(GL_TEXTURE_2D, g->parc_depth[1]);
    }
    glActiveTexture(GL_TEXTURE0);
    glBindTexture(GL_TEXTURE_3D, g->atlas);
    return parc;
}

/* Whether a ray reached (feedback at frame) a leaf that draws coarser than level-0 data,
 * which has no stored gradients: 2 when one of them is a leaf of a coarser level (drawn so
 * in every frame of this cut), 1 when all are level-0 leaves waiting for their own brick
 * (drawn from an ancestor's), 0 when none is. */
static int coarse_reached(const vv__gl_frame *f, const uint32_t *feedback, uint32_t frame)
{
    int hole = 0;
    for (int i = 0; i < f->nnodes; i++) {
        const vv__wsnode *nd = &f->nodes[i];
        if (nd->child < 0 && nd->slot >= 0 && nd->data[3] != 1.0f && nd->brick_id >= 0 &&
            feedback[nd->brick_id] == frame) {
            if (nd->level > 0)
                return 2;
            hole = 1;
        }
    }
    return hole;
}

/* Non-zero when every point of the world box (min corner, edge) lies behind the plane of
 * the eye, facing the view (no perspective ray meets it). */
static int box_behind(const vv__cam *c, const float box[4])
{
    for (int i = 0; i < 8; i++) {
        float d = 0;
        for (int a = 0; a < 3; a++)
            d += (box[a] + ((i >> a) & 1 ? box[3] : 0) - c->eye[a]) * c->fwd[a];
        if (d > 0)
            return 0;
    }
    return 1;
}

/* A leaf of the working set with something to draw: a brick (its own or an ancestor's), or
 * a hole waiting for one; with --brute, empty leaves too. */
static int drawn_leaf(const vv__gl_frame *f, const vv__wsnode *nd)
{
    return nd->child < 0 && (nd->slot != VV__SLOT_EMPTY || nd->brick_id >= 0 || f->brute);
}

/* The blocks of 4 x 2 pixels that rays can draw in: those the screen rectangle of a leaf
 * overlaps (with a pixel to spare) where the leaf is sampled (not empty) or waits for its
 * brick (a hole, which the feedback must reach), and those of the surfaces' bounds; all of
 * them in brute force. A ray that meets only other leaves leaves its pixel clear. On
 * llvmpipe, whose SIMD lanes run every branch, a ray that misses costs nearly what one that
 * samples does, so the caster is dispatched over these blocks alone: eight invocations (one
 * vector of lanes) per block, 32 blocks per work group, listed by 16 x 16 tiles (a whole
 * tile is one group) as x | y << 16 and padded to whole groups with ~0. split: two lists,
 * one after the other, the blocks the surfaces' bounds cover first (*nfirst entries), then the
 * others, so that those are drawn by the caster without surfaces. Returns the number of
 * entries, -1 when out of memory; *all is set when every block is listed. */
static long block_list(vv__gl *g, const vv__gl_frame *f, int split, long *nfirst, int *all)
{
    const vv__cam *c = f->cam;
    int bw = (c->width + 3) / 4, bh = (c->height + 1) / 2;
    int tw = (bw + 3) / 4, th = (bh + 7) / 8;
    size_t cap = (size_t)tw * (size_t)th * 32 + 64;
    if (g->blocks_cap < cap) {
        uint32_t *b = realloc(g->blocks, cap * sizeof *b);
        if (b == NULL)
            return -1;
        g->blocks = b;
        uint8_t *m = realloc(g->block_mask, cap);
        if (m == NULL)
            return -1;
        g->block_mask = m;
        g->blocks_cap = cap;
    }
    uint8_t *mask = g->block_mask;
    int every = 0;
    memset(mask, 0, (size_t)bw * (size_t)bh);
    /* The leaves of every volume, then the bounds of every surface and the box of the
     * meshes (as cubes). */
    static const double identity[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
    int nsurf = f->world ? f->world->surface_count : 0;
    int mesh = f->bvh && f->bvh->nnodes > 0;
    for (int k = 0; k < f->nvol + nsurf + mesh && !every; k++) {
        int lo = 0, hi = 1;
        const double *v2w = identity;
        if (k < f->nvol) {
            lo = f->vols[k].root;
            hi = lo + f->vols[k].nnodes;
            v2w = f->vols[k].place->v2w;
        } else if (k < f->nvol + nsurf && f->world->surfaces[k - f->nvol].hidden) {
            continue;
        }
        for (int i = lo; i < hi; i++) {
            float box[4], r[4];
            if (k < f->nvol) {
                const vv__wsnode *nd = &f->nodes[i];
                if (!drawn_leaf(f, nd))
                    continue;
                memcpy(box, nd->box, sizeof box);
            } else if (k == f->nvol + nsurf) {
                const vv__mesh_node *root = &f->bvh->nodes[0];
                box[3] = 0;
                for (int a = 0; a < 3; a++) {
                    box[a] = root->lo[a];
                    box[3] = fmaxf(box[3], root->hi[a] - root->lo[a]);
                }
            } else {
                const vv_surface *sf = &f->world->surfaces[k - f->nvol];
                box[3] = 0;
                for (int a = 0; a < 3; a++) {
                    box[a] = (float)sf->lo[a];
                    box[3] = fmaxf(box[3], (float)(sf->hi[a] - sf->lo[a]));
                }
            }
            if (vv__cam_box_rect(c, v2w, box, r) != 0) {
                if (k >= f->nvol && c->type == 0 && box_behind(c, box))
                    continue; /* a surface's bounds wholly behind the eye */
                every = 1;
                break;
            }
            float x0 = fmaxf(ceilf(r[0] - 1), 0), y0 = fmaxf(ceilf(r[1] - 1), 0);
            float x1 = fminf(floorf(r[2] + 1), (float)(c->width - 1));
            float y1 = fminf(floorf(r[3] + 1), (float)(c->height - 1));
            if (!(x0 <= x1 && y0 <= y1))
                continue;
            int bx0 = (int)x0 / 4, bx1 = (int)x1 / 4;
            uint8_t bit = k < f->nvol || k == f->nvol + nsurf ? 1 : 2;
            for (int by = (int)y0 / 2; by <= (int)y1 / 2; by++)
                for (int bx = bx0; bx <= bx1; bx++)
                    mask[(size_t)by * (size_t)bw + bx] |= bit;
        }
    }
    if (every)
        memset(mask, 3, (size_t)bw * (size_t)bh);
    long n = 0, total = 0;
    *nfirst = 0;
    for (int pass = split ? 0 : 1; pass < 2; pass++) {
        /* pass 0: the surfaces' blocks; pass 1: the others (all, unsplit) */
        for (int ty = 0; ty < th; ty++)
            for (int tx = 0; tx < tw; tx++)
                for (int k = 0; k < 32; k++) {
                    int bx = 4 * tx + (k & 3), by = 8 * ty + (k >> 2);
                    if (bx >= bw || by >= bh)
                        continue;
                    uint8_t m = mask[(size_t)by * (size_t)bw + bx];
                    total += pass == 1;
                    if (pass == 0 ? (m & 2) != 0 : split ? m == 1 : m != 0)
                        g->blocks[n++] = (uint32_t)bx | (uint32_t)by << 16;
                }
        while (n % 32)
            g->blocks[n++] = UINT32_MAX;
        if (pass == 0)
            *nfirst = n;
    }
    long listed = 0;
    for (long i = 0; i < n; i++)
        listed += g->blocks[i] != UINT32_MAX;
    *all = listed == total;
    return n;
}

/* The blocks of one volume's dispatch by the variant of one volume (one_volume_groups). */
typedef struct {
    int vol;
    long first, count;
} vol_group;

/* A world's blocks whose 16 x 16 tile lists one volume alone, regrouped to be cast by the
 * variant of one volume (NVOL1: no lists, every array index constant) with that volume's
 * record: on llvmpipe the lists' and overlaps' code costs each ray of the variant of several
 * volumes passes of its own, whether the ray needs them or not. The blocks of [from, *nb) go
 * to g->gblocks after those before from (kept as they are): each such volume's first (a group
 * padded to whole work groups of 32 blocks; a volume with fewer keeps them with the others),
 * then the others, from *rest0. Returns the number of groups in grp (at most
 * VV_MAX_VOLUMES; 0: none, g->blocks stays), -1 out of memory; *nb becomes the new length. */
static int one_volume_groups(vv__gl *g, const vv__gl_frame *f, int tiles_x, long from, long *nb,
                             long *rest0, vol_group *grp)
{
    const uint32_t *t = g->tiles;
    long n = *nb, cnt[VV_MAX_VOLUMES] = {0};
    for (long i = from; i < n; i++) {
        uint32_t b = g->blocks[i];
        if (b == UINT32_MAX)
            continue;
        long tile = (long)((b & 0xffffu) >> 2) + (long)(b >> 19) * tiles_x;
        if (t[tile + 1] - t[tile] == 1)
            cnt[t[t[tile]]]++;
    }
    int ng = 0;
    long at = from;
    for (int k = 0; k < f->nvol; k++)
        if (cnt[k] >= 32) {
            grp[ng] = (vol_group){k, at, (cnt[k] + 31) / 32 * 32};
            at += grp[ng++].count;
        }
    if (ng == 0)
        return 0;
    size_t need = (size_t)(at + n);
    if (g->gblocks_cap < need) {
        uint32_t *p = realloc(g->gblocks, need * sizeof *p);
        if (p == NULL)
            return -1;
        g->gblocks = p;
        g->gblocks_cap = need;
    }
    memcpy(g->gblocks, g->blocks, (size_t)from * sizeof *g->blocks);
    long fill[VV_MAX_VOLUMES], rest = at;
    int gi[VV_MAX_VOLUMES];
    for (int k = 0; k < f->nvol; k++)
        gi[k] = -1;
    for (int j = 0; j < ng; j++) {
        gi[grp[j].vol] = j;
        fill[j] = grp[j].first;
    }
    for (long i = from; i < n; i++) {
        uint32_t b = g->blocks[i];
        if (b == UINT32_MAX)
            continue;
        long tile = (long)((b & 0xffffu) >> 2) + (long)(b >> 19) * tiles_x;
        int j = t[tile + 1] - t[tile] == 1 ? gi[t[t[tile]]] : -1;
        g->gblocks[j >= 0 ? fill[j]++ : rest++] = b;
    }
    for (int j = 0; j < ng; j++)
        while (fill[j] < grp[j].first + grp[j].count)
            g->gblocks[fill[j]++] = UINT32_MAX;
    while ((rest - at) % 32)
        g->gblocks[rest++] = UINT32_MAX;
    *rest0 = at;
    *nb = rest;
    return ng;
}

/* The least distance along any ray of the camera at which it can enter volume k's box (a
 * lower bound: the distance to the box of its world corners; -1e30 for light-field rays). */
static float near_distance(const vv__gl_frame *f, int k)
{
    const vv__cam *c = f->cam;
    if (c->type == 2)
        return -1e30f;
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300}, along = 1e300;
    for (int i = 0; i < 8; i++) {
        double p[3], q[3];
        for (int a = 0; a < 3; a++)
            p[a] = (i >> a) & 1 ? f->vols[k].dims[a] : 0;
        vv__place_point(f->vols[k].place->v2w, p, q);
        double d = 0;
        for (int a = 0; a < 3; a++) {
            lo[a] = q[a] < lo[a] ? q[a] : lo[a];
            hi[a] = q[a] > hi[a] ? q[a] : hi[a];
            d += (q[a] - c->eye[a]) * c->fwd[a];
        }
        along = d < along ? d : along;
    }
    if (c->type == 1)
        return (float)along - 1e-3f;
    double d2 = 0;
    for (int a = 0; a < 3; a++) {
        double e = c->eye[a] < lo[a]   ? lo[a] - c->eye[a]
                   : c->eye[a] > hi[a] ? c->eye[a] - hi[a]
                                       : 0;
        d2 += e * e;
    }
    /* A little less, for the float arithmetic of the shader's slab test. */
    return (float)(sqrt(d2) * (1 - 1e-5)) - 1e-3f;
}

/* Marks in cov (tw x th tiles) the tiles whose pixels can see box (a cube in the volume's
 * coordinates, placed by v2w): every tile for a box with a corner at or behind the eye. */
static void cover_box(const vv__cam *c, const double v2w[12], const float box[4], int tw, int th,
                      uint8_t *cov)
{
    float r[4];
    if (vv__cam_box_rect(c, v2w, box, r) != 0) {
        memset(cov, 1, (size_t)tw * (size_t)th);
        return;
    }
    int x0 = (int)fmaxf(floorf((r[0] - 1) / 16), 0), y0 = (int)fmaxf(floorf((r[1] - 1) / 16), 0);
    float x1 = fminf(floorf((r[2] + 1) / 16), (float)(tw - 1));
    float y1 = fminf(floorf((r[3] + 1) / 16), (float)(th - 1));
    for (int y = y0; y <= (int)y1 && y1 >= 0; y++)
        for (int x = x0; x <= (int)x1 && x1 >= 0; x++)
            cov[y * tw + x] = 1;
}

/* Per 16 x 16 tile, the volumes whose leaves with something to draw its pixels can see (the
 * leaves block_list() draws; all tiles for a leaf with a corner at or behind the eye), into
 * tiles_buf (binding 6): tile offsets into the buffer (tiles + 1 of them), then the volume
 * indices, tile by tile, each tile's by near distance (near[]). *tiles_x receives the tiles
 * across. */
static int tile_lists(vv__gl *g, const vv__gl_frame *f, const float *near, int *tiles_x,
                      vv_error *err)
{
    const vv__cam *c = f->cam;
    int tw = (c->width + 15) / 16, th = (c->height + 15) / 16, nt = tw * th;
    uint8_t *cov = calloc((size_t)(f->nvol > 0 ? f->nvol : 1) * (size_t)nt, 1);
    if (cov == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    size_t total = 0;
    for (int k = 0; k < f->nvol; k++) {
        const vv__gl_vol *vol = &f->vols[k];
        uint8_t *ck = cov + (size_t)k * (size_t)nt;
        for (int i = vol->root; i < vol->root + vol->nnodes; i++) {
            const vv__wsnode *nd = &f->nodes[i];
            if (drawn_leaf(f, nd))
                cover_box(c, vol->place->v2w, nd->box, tw, th, ck);
        }
        for (int i = 0; i < nt; i++)
            total += ck[i];
    }
    /* Then the list of every volume, for reflected rays. */
    size_t need = (size_t)nt + 1 + total + (size_t)f->nvol;
    if (g->tiles_cap < need) {
        uint32_t *t = realloc(g->tiles, need * sizeof *t);
        if (t == NULL) {
            free(cov);
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
        g->tiles = t;
        g->tiles_cap = need;
    }
    uint32_t *t = g->tiles;
    memset(t, 0, ((size_t)nt + 1) * sizeof *t);
    for (int k = 0; k < f->nvol; k++)
        for (int i = 0; i < nt; i++)
            t[i + 1] += cov[(size_t)k * (size_t)nt + (size_t)i];
    t[0] = (uint32_t)nt + 1;
    for (int i = 0; i < nt; i++)
        t[i + 1] += t[i];
    /* Fill in order of near distance (each tile's list then runs nearest first; ties in
     * world order), the offsets moving on and set back after. */
    int *order = malloc((size_t)(f->nvol > 0 ? f->nvol : 1) * sizeof *order);
    if (order == NULL) {
        free(cov);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    /* Insertion by near distance, ties in world order (at most VV_MAX_VOLUMES). */
    for (int k = 0; k < f->nvol; k++) {
        int j = k;
        for (; j > 0 && near[order[j - 1]] > near[k]; j--)
            order[j] = order[j - 1];
        order[j] = k;
    }
    for (int o = 0; o < f->nvol; o++) {
        int k = order[o];
        for (int i = 0; i < nt; i++)
            if (cov[(size_t)k * (size_t)nt + (size_t)i])
                t[t[i]++] = (uint32_t)k;
    }
    free(order);
    for (int i = nt; i > 0; i--)
        t[i] = t[i - 1];
    t[0] = (uint32_t)nt + 1;
    g->all_first = (int)(need - (size_t)f->nvol);
    for (int k = 0; k < f->nvol; k++)
        t[g->all_first + k] = (uint32_t)k;
    free(cov);
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->tiles_buf);
    glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)(need * sizeof *t), t, GL_STREAM_DRAW);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 6, g->tiles_buf);
    *tiles_x = tw;
    return VV_OK;
}

/* Per-volume records of the shader (its Vol, std140 in a uniform block of VV_MAX_VOLUMES,
 * and its Cut, std430). */
typedef struct gl_vol {
    float w2v[16], g2w[16];
    float dims[4], shade[4], light[4], lcolor[4];
    int32_t a[4], b[4], c[4];
} gl_vol;

typedef struct gl_cut {
    float m[16];
    int32_t kind[4];
    float a[4], b[4];
} gl_cut;

/* A row-major 3 x n (n = 3 or 4) matrix as a column-major GLSL mat4. */
static void col_major(const float *rows, int n, float out[16])
{
    memset(out, 0, 16 * sizeof *out);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < n; c++)
            out[4 * c + r] = rows[n * r + c];
    out[15] = 1;
}

/* A whole specular exponent up to 255, raised by squaring in the shader (checked before the
 * conversion, which is undefined beyond the int range); -1 for others. */
static int shin_int_of(float shin)
{
    return shin >= 0 && shin <= 255 && shin == floorf(shin) ? (int)shin : -1;
}

/* The volume records, cuts and (with surfaces) the surfaces' table into their buffers;
 * *ncuts receives the cuts of all volumes, *spec_int whether every exponent is whole. */
static int records_upload(vv__gl *g, const vv__gl_frame *f, const int *tf_first,
                          const int *lut_offset, const float *near, int *ncuts, int *spec_int,
                          int *csg_at, vv_error *err)
{
    if (g->vols_buf == 0) {
        glGenBuffers(1, &g->vols_buf);
        glGenBuffers(1, &g->cuts_buf);
        glGenBuffers(1, &g->csg_buf);
        glGenBuffers(1, &g->tiles_buf);
    }
    int nc = 0;
    for (int k = 0; k < f->nvol; k++)
        nc += f->vols[k].sh.cuts.n;
    gl_vol *vols = calloc((size_t)(f->nvol > 0 ? f->nvol : 1), sizeof *vols);
    gl_cut *cuts = calloc((size_t)(nc > 0 ? nc : 1), sizeof *cuts);
    if (vols == NULL || cuts == NULL) {
        free(vols);
        free(cuts);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    int at = 0;
    *spec_int = 1;
    for (int k = 0; k < f->nvol; k++) {
        const vv__gl_vol *wv = &f->vols[k];
        const vv__shade *sh = &wv->sh;
        gl_vol *o = &vols[k];
        float w2v[12];
        for (int i = 0; i < 12; i++)
            w2v[i] = (float)wv->place->w2v[i];
        col_major(w2v, 4, o->w2v);
        col_major(sh->g2w, 3, o->g2w);
        for (int a = 0; a < 3; a++) {
            o->dims[a] = wv->dims[a];
            o->light[a] = sh->light_dir[a];
            o->lcolor[a] = sh->light_color[a];
        }
        o->dims[3] = sh->type_max;
        o->light[3] = sh->headlight ? 1.0f : 0.0f;
        o->lcolor[3] = wv->gradient_scale;
        o->shade[0] = sh->ka;
        o->shade[1] = sh->kd;
        o->shade[2] = sh->ks;
        o->shade[3] = sh->shininess;
        o->a[0] = wv->root;
        o->a[1] = tf_first[k];
        o->a[2] = wv->priority;
        o->a[3] = sh->shading;
        o->b[0] = at;
        o->b[1] = sh->cuts.n;
        o->b[2] = wv->bound;
        o->b[3] = lut_offset[k];
        o->c[0] = shin_int_of(sh->shininess);
        memcpy(&o->c[1], &near[k], sizeof near[k]);
        o->c[2] = wv->label_lut != NULL && sh->labels != VV_LABELS_NONE;
        *spec_int &= o->c[0] >= 0 || !sh->shading;
        for (int i = 0; i < sh->cuts.n; i++, at++) {
            col_major(sh->cuts.m[i], 4, cuts[at].m);
            cuts[at].kind[0] = sh->cuts.type[i];
            cuts[at].kind[1] = sh->cuts.keep_outside[i];
            memcpy(cuts[at].a, sh->cuts.a[i], 3 * sizeof(float));
            memcpy(cuts[at].b, sh->cuts.b[i], 3 * sizeof(float));
        }
    }
    glBindBuffer(GL_UNIFORM_BUFFER, g->vols_buf);
    glBufferData(GL_UNIFORM_BUFFER, (GLsizeiptr)(VV_MAX_VOLUMES * sizeof *vols), NULL,
                 GL_STREAM_DRAW);
    glBufferSubData(GL_UNIFORM_BUFFER, 0, (GLsizeiptr)((size_t)f->nvol * sizeof *vols), vols);
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->cuts_buf);
    glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)((size_t)(nc > 0 ? nc : 1) * sizeof *cuts),
                 cuts, GL_STREAM_DRAW);
    free(vols);
    free(cuts);
    glBindBufferBase(GL_UNIFORM_BUFFER, 0, g->vols_buf);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 4, g->cuts_buf);
    *ncuts = nc;
    int quad0 = 0, pert0 = 0, op0 = 0;
    size_t ncsg = f->world ? vv__csg_floats(f->world, NULL, &quad0, &pert0, &op0) : 0;
    float *csg = malloc((ncsg > 0 ? ncsg : 1) * sizeof *csg);
    if (csg == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    csg[0] = 0;
    if (ncsg > 0)
        vv__csg_floats(f->world, csg, &quad0, &pert0, &op0);
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->csg_buf);
    glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)((ncsg > 0 ? ncsg : 1) * sizeof *csg), csg,
                 GL_STREAM_DRAW);
    free(csg);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 7, g->csg_buf);
    /* The meshes: nodes, triangles, materials and cuts in one buffer. */
    if (f->bvh && f->bvh->ntris > 0) {
        if (g->mesh_buf == 0)
            glGenBuffers(1, &g->mesh_buf);
        if (g->mesh_gen != f->bvh->gen) {
            size_t nf = vv__mesh_floats(f->bvh, f->world, NULL, &g->mesh_tri0, &g->mesh_mat0);
            float *mf = malloc(nf * sizeof *mf);
            if (mf == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the meshes");
            vv__mesh_floats(f->bvh, f->world, mf, &g->mesh_tri0, &g->mesh_mat0);
            glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->mesh_buf);
            glBufferData(GL_SHADER_STORAGE_BUFFER, (GLsizeiptr)(nf * sizeof *mf), mf,
                         GL_STATIC_DRAW);
            free(mf);
            if (glGetError() != GL_NO_ERROR) {
                g->mesh_gen = 0;
                return vv_error_set(err, VV_ENOMEM, 0, "GL: no room for the meshes' %zu floats",
                                    nf);
            }
            g->mesh_gen = f->bvh->gen;
            g->mesh_nodes = f->bvh->nnodes;
        }
        glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 8, g->mesh_buf);
    }
    csg_at[0] = quad0;
    csg_at[1] = pert0;
    csg_at[2] = op0;
    return VV_OK;
}

/* One dispatch of the ray caster's variant v over nblocks listed blocks from block0 (the
 * frame's textures and buffers bound; reset: the sample counter starts from 0);
 * read_back() fetches the results. */
/* The ray tracer's uniforms: lights, the shadow grid, bounces. */
static void trace_uniforms(vv__gl *g, GLuint p, const vv__trace *t)
{
    float lv[VV_MAX_LIGHTS][4] = {{0}}, lc[VV_MAX_LIGHTS][3] = {{0}}, la[VV_MAX_LIGHTS][3] = {{0}};
    for (int l = 0; l < t->nl; l++) {
        memcpy(lv[l], t->l[l].v, 3 * sizeof(float));
        lv[l][3] = (float)t->l[l].point;
        memcpy(lc[l], t->l[l].color, sizeof lc[l]);
        memcpy(la[l], t->l[l].att, sizeof la[l]);
    }
    u1i(p, "ntl", t->nl);
    glUniform4fv(glGetUniformLocation(p, "tl_v"), VV_MAX_LIGHTS, &lv[0][0]);
    glUniform3fv(glGetUniformLocation(p, "tl_c"), VV_MAX_LIGHTS, &lc[0][0]);
    glUniform3fv(glGetUniformLocation(p, "tl_att"), VV_MAX_LIGHTS, &la[0][0]);
    u1i(p, "tr_shadows", t->shadows);
    u3(p, "sg_lo", t->lo);
    u1f(p, "sg_h", t->h);
    glUniform3iv(glGetUniformLocation(p, "sg_n"), 1, t->n);
    u1i(p, "shadow_tex", 7);
    u1i(p, "tr_bounces", t->bounces);
    u3(p, "tr_bg", t->bg);
    u1f(p, "tr_eps", t->eps);
    u1i(p, "all_first", g->all_first);
}

/* The uniforms every program of the caster's family reads. */
static void frame_uniforms(vv__gl *g, const vv__gl_frame *f, GLuint p, int parc, int tiles_x,
                           const int *csg_at, int wmesh)
{
    const vv__cam *c = f->cam;
    const vv__shade *sh = &f->vols[0].sh;
    u1i(p, "atlas", 0);
    u1i(p, "grad_atlas", 1);
    u1i(p, "label_atlas", 2);
    u1i(p, "parc_near", 3);
    u1i(p, "parc_far", 4);
    u1i(p, "node_tex", 5);
    u1i(p, "tf_tex", 6);
    u1i(p, "parc", parc);
    u1f(p, "parc_tmax", f->parc_tmax);
    u1i(p, "brute", f->brute);
    u1i(p, "label_comp", sh->label_comp);
    u1f(p, "tint", sh->tint);
    glUniform3fv(glGetUniformLocation(p, "compare_colors"), 4, &vv_compare_colors[0][0]);
    set_camera(p, c);
    u1i(p, "nvol", f->nvol);
    u1i(p, "tiles_x", tiles_x);
    u1i(p, "brick_apron", f->A);
    u1i(p, "slot_edge", g->S);
    u1i(p, "cell_edge", f->cell_edge);
    float texels[3] = {(float)(g->slots[0] * g->S), (float)(g->slots[1] * g->S),
                       (float)(g->slots[2] * g->S)};
    u3(p, "atlas_texels", texels);
    u1f(p, "step_vox", sh->step);
    u1f(p, "ert", sh->ert);
    u1f(p, "iso", sh->iso);
    u1i(p, "jitter", sh->jitter);
    u3(p, "bnd", sh->bnd);
    u1f(p, "view_dep", sh->view_dep);
    glUniform1ui(glGetUniformLocation(p, "frame"), f->frame);
    glUniform1ui(glGetUniformLocation(p, "total_bricks"), f->total_bricks);
    u1i(p, "nsurf", f->world ? f->world->surface_count : 0);
    if (wmesh) {
        u1i(p, "mesh_tri0", g->mesh_tri0);
        u1i(p, "mesh_mat0", g->mesh_mat0);
        u1i(p, "mesh_nodes", g->mesh_nodes);
    }
    u1i(p, "csg_quad0", csg_at[0]);
    u1i(p, "csg_pert0", csg_at[1]);
    u1i(p, "csg_op0", csg_at[2]);
    u1f(p, "surf_step", f->surf_step);
    u1i(p, "surf_headlight", sh->headlight);
    u3(p, "surf_light", sh->light_dir);
    u3(p, "surf_lcolor", sh->light_color);
    if (f->trace)
        trace_uniforms(g, p, f->trace);
    u1i(p, "clip_on", f->clip_lo != NULL);
    if (f->clip_lo) {
        float lo[3], hi[3];
        for (int a = 0; a < 3; a++) {
            lo[a] = (float)fmax(f->clip_lo[a], -1e30);
            hi[a] = (float)fmin(f->clip_hi[a], 1e30);
        }
        u3(p, "clip_lo", lo);
        u3(p, "clip_hi", hi);
    }
}

static int cast(vv__gl *g, const vv__gl_frame *f, const variant *v, int parc, int tiles_x,
                const int *csg_at, GLuint block0, GLuint nblocks, int reset, size_t fb_bytes,
                double *gpu_ms, vv_error *err)
{
    GLuint p;
    int rc = variant_program(g, v, &p, err);
    if (rc != VV_OK)
        return rc;
    glUseProgram(p);
    frame_uniforms(g, f, p, parc, tiles_x, csg_at, v->wmesh);
    glUniform1ui(glGetUniformLocation(p, "block0"), block0);
    glUniform1i(glGetUniformLocation(p, "one_vol"), v->one_vol);
    dispatch(g, nblocks / 32, 1, fb_bytes, reset, gpu_ms);
    return VV_OK;
}

static uint64_t fnv(uint64_t h, const void *p, size_t n)
{
    const unsigned char *b = p;
    for (size_t i = 0; i < n; i++)
        h = (h ^ b[i]) * 0x100000001b3ULL;
    return h;
}

/* A hash of everything the shadow grids depend on: the working sets (nodes and their slots),
 * each volume's TF, placement, cuts and mode, the lights and grid, the surfaces and meshes.
 * The grids are filled again only when it changes (a still view of a converged frame reuses
 * them). */
static uint64_t shadow_key(const vv__gl_frame *f)
{
    uint64_t h = 0xcbf29ce484222325ULL;
    h = fnv(h, f->nodes, (size_t)f->nnodes * sizeof *f->nodes);
    for (int k = 0; k < f->nvol; k++) {
        const vv__gl_vol *v = &f->vols[k];
        h = fnv(h, v->tf_table, VV_TF_SIZE * 4 * sizeof(float));
        h = fnv(h, v->place->w2v, sizeof v->place->w2v);
        h = fnv(h, &v->sh.cuts, sizeof v->sh.cuts);
        h = fnv(h, &v->sh.iso, sizeof v->sh.iso);
        h = fnv(h, &v->sh.mode, sizeof v->sh.mode);
        h = fnv(h, &v->root, sizeof v->root);
        h = fnv(h, &v->bound, sizeof v->bound);
    }
    const vv__trace *t = f->trace;
    h = fnv(h, t->l, sizeof t->l);
    h = fnv(h, &t->nl, sizeof t->nl);
    h = fnv(h, t->lo, sizeof t->lo);
    h = fnv(h, &t->h, sizeof t->h);
    h = fnv(h, t->n, sizeof t->n);
    h = fnv(h, &f->A, sizeof f->A);
    if (f->world) {
        h = fnv(h, f->world->surfaces, sizeof f->world->surfaces);
        h = fnv(h, &f->world->csg, sizeof f->world->csg);
        h = fnv(h, &f->world->surface_count, sizeof f->world->surface_count);
        h = fnv(h, f->world->meshes, sizeof f->world->meshes);
    }
    if (f->bvh)
        h = fnv(h, &f->bvh->gen, sizeof f->bvh->gen);
    return h ? h : 1;
}

/* The ray tracer's shadow grids: per light, one dispatch per front of planes away from the
 * light's (render_trace.c, vv__trace_sweep), into shadow_tex, which the caster then reads on
 * unit 7. */
static int shadow_pass(vv__gl *g, const vv__gl_frame *f, const variant *cv, int tiles_x,
                       const int *csg_at, double *ms, vv_error *err)
{
    const vv__trace *t = f->trace;
    double t0 = vv_now();
    int dims[3] = {t->n[0], t->n[1], t->n[2] * (t->nl > 0 ? t->nl : 1)};
    if (g->shadow_tex == 0 || memcmp(dims, g->shadow_dims, sizeof dims) != 0) {
        if (g->shadow_tex)
            glDeleteTextures(1, &g->shadow_tex);
        glGenTextures(1, &g->shadow_tex);
        glActiveTexture(GL_TEXTURE7);
        glBindTexture(GL_TEXTURE_3D, g->shadow_tex);
        glTexStorage3D(GL_TEXTURE_3D, 1, GL_R32F, dims[0], dims[1], dims[2]);
        linear_clamped();
        if (glGetError() != GL_NO_ERROR) {
            glDeleteTextures(1, &g->shadow_tex);
            g->shadow_tex = 0;
            return vv_error_set(err, VV_ENOMEM, 0, "GL: no room for a %d x %d x %d shadow grid",
                                dims[0], dims[1], dims[2]);
        }
        memcpy(g->shadow_dims, dims, sizeof dims);
        g->shadow_key = 0;
    }
    uint64_t key = t->shadows ? shadow_key(f) : 0;
    if (t->shadows && key != g->shadow_key) {
        g->shadow_key = 0;
        variant sv = *cv;
        sv.trace = 0;
        sv.shadow = 1;
        sv.labels = 0;
        sv.lab_all = 0;
        sv.grad = 0;
        GLuint p;
        int rc = variant_program(g, &sv, &p, err);
        if (rc != VV_OK)
            return rc;
        glUseProgram(p);
        frame_uniforms(g, f, p, 0, tiles_x, csg_at, sv.wmesh);
        glBindImageTexture(2, g->shadow_tex, 0, GL_TRUE, 0, GL_READ_WRITE, GL_R32F);
        GLint lf = glGetUniformLocation(p, "sp_front"), ll = glGetUniformLocation(p, "sp_light");
        for (int l = 0; l < t->nl; l++) {
            int a = t->axis[l], nbc = t->n[(a + 1) % 3] * t->n[(a + 2) % 3];
            glUniform1i(ll, l);
            u1i(p, "sp_axis", a);
            u1i(p, "sp_i0", t->i0[l]);
            for (int fr = 0; fr < t->fronts[l]; fr++) {
                glUniform1i(lf, fr);
                glDispatchCompute((GLuint)((2 * nbc + 255) / 256), 1, 1);
                glMemoryBarrier(GL_SHADER_IMAGE_ACCESS_BARRIER_BIT);
            }
        }
        glMemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT);
        glFinish();
        g->shadow_key = key;
    }
    glActiveTexture(GL_TEXTURE7);
    glBindTexture(GL_TEXTURE_3D, g->shadow_tex);
    glActiveTexture(GL_TEXTURE0);
    GLenum e = glGetError();
    if (e != GL_NO_ERROR)
        return vv_error_set(err, VV_EGPU, (int)e, "GL: error 0x%x in the shadow pass", e);
    if (ms)
        *ms = (vv_now() - t0) * 1e3;
    return VV_OK;
}

/* The frame's dispatches: with surfaces (split), the blocks [0, nfirst) their bounds cover by
 * v and the others by v without surfaces; of those, the groups of one volume by the variant of
 * one volume, then [rest0, nb). *gpu_ms: their sum. */
static int cast_all(vv__gl *g, const vv__gl_frame *f, const variant *v, int parc, int tiles_x,
                    const int *csg_at, long nfirst, long nb, int split, const vol_group *grp,
                    int ngrp, long rest0, size_t fb_bytes, double *gpu_ms, vv_error *err)
{
    double sum = 0, ms = 0;
    int rc = VV_OK, reset = 1;
    variant w = *v;
    if (split) {
        rc = cast(g, f, v, parc, tiles_x, csg_at, 0, (GLuint)nfirst, 1, fb_bytes, &ms, err);
        sum += ms;
        reset = 0;
        w.wsurf = 0;
    }
    variant o = w;
    o.nvol1 = 1;
    o.trim = 0; /* (no lists to trim: the same program as a world of one's) */
    for (int j = 0; j < ngrp && rc == VV_OK; j++) {
        o.one_vol = grp[j].vol;
        rc = cast(g, f, &o, parc, tiles_x, csg_at, (GLuint)grp[j].first, (GLuint)grp[j].count,
                  reset, fb_bytes, &ms, err);
        sum += ms;
        reset = 0;
    }
    if (rc == VV_OK && (nb > rest0 || reset)) {
        rc = cast(g, f, &w, parc, tiles_x, csg_at, (GLuint)rest0, (GLuint)(nb - rest0), reset,
                  fb_bytes, &ms, err);
        sum += ms;
    }
    if (gpu_ms)
        *gpu_ms = sum;
    return rc;
}

int vv__gl_render(vv__gl *g, const vv__gl_frame *f, float *rgba_out, uint32_t *feedback,
                  double *gpu_ms, vv_error *err)
{
    const vv__cam *c = f->cam;
    const vv__shade *sh = &f->vols[0].sh;
    if (f->nvol < 1 || f->nvol > VV_MAX_VOLUMES)
        return vv_error_set(err, VV_EINVAL, 0, "a frame of %d volumes", f->nvol);
    image_setup(g, c->width, c->height);
    size_t fb_bytes = feedback_setup(g, f->total_bricks);
    nodes_upload(g, f->nodes, f->nnodes);
    int tf_first[VV_MAX_VOLUMES], lut_offset[VV_MAX_VOLUMES], csg_at[3];
    int rc = tf_upload(g, f, tf_first, err);
    if (rc != VV_OK)
        return rc;
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 2, g->fb_buf);
    int labels = g->label_atlas ? f->labels : 0;
    lut_upload(g, f, lut_offset);
    if (labels) {
        glActiveTexture(GL_TEXTURE2);
        glBindTexture(GL_TEXTURE_3D, g->label_atlas);
    }
    int ncuts = 0, spec_int = 1;
    float near[VV_MAX_VOLUMES];
    for (int k = 0; k < f->nvol; k++)
        near[k] = near_distance(f, k);
    if ((rc = records_upload(g, f, tf_first, lut_offset, near, &ncuts, &spec_int, csg_at,
                             err)) != VV_OK)
        return rc;
    int surf = f->world && f->world->surface_count > 0;
    int mesh = f->bvh && f->bvh->ntris > 0;
    int nvol1 = f->nvol == 1 && !surf && !mesh, tiles_x = 0;
    if (!nvol1 && (rc = tile_lists(g, f, near, &tiles_x, err)) != VV_OK)
        return rc;
    glBindImageTexture(0, g->image, 0, GL_FALSE, 0, GL_WRITE_ONLY, GL_RGBA32F);
    glBindImageTexture(1, g->ids_image, 0, GL_FALSE, 0, GL_WRITE_ONLY, GL_RG32UI);
    glActiveTexture(GL_TEXTURE1);
    glBindTexture(GL_TEXTURE_3D, g->grad_atlas ? g->grad_atlas : g->atlas);
    int parc = bind_parc_atlas(g, c, f->parc);
    /* 0 no volume shades, 1 some, 2 all; lab_all: every volume draws the label mode. */
    int shaded = 0, lab_all = 1;
    for (int k = 0; k < f->nvol; k++) {
        shaded += f->vols[k].sh.shading != 0;
        lab_all &= f->vols[k].label_lut != NULL && f->vols[k].sh.labels != VV_LABELS_NONE;
    }
    int shading = shaded == 0 ? 0 : shaded == f->nvol ? 2 : 1;
    /* Trimming the empty ends of each volume along the ray pays where most volumes are large:
     * 16 phantoms of 256^3 (8 bricks across) draw in 291-298 ms with it, 480-510 without;
     * 125 of 64^3 (2 across) in 979-1 012 ms with it, 813-819 without. */
    int large = 0;
    for (int k = 0; k < f->nvol; k++) {
        float edge = fmaxf(f->vols[k].dims[0], fmaxf(f->vols[k].dims[1], f->vols[k].dims[2]));
        large += edge >= 4.0f * (float)(g->S - 2 * f->A);
    }
    variant v = {.mode = sh->mode & 3,
                 .shading = shading,
                 .labels = labels >= 0 && labels < 6 ? labels : 0,
                 .cuts = ncuts > 0,
                 .grad = 0,
                 .spec_int = spec_int,
                 .nvol1 = nvol1,
                 .wsurf = surf,
                 .lab_all = labels != 0 && lab_all,
                 .wmesh = mesh,
                 .trace = f->trace != NULL,
                 .trim = !nvol1 && 2 * large >= f->nvol};
    /* With surfaces, the rays whose blocks no surface's bounds cover are cast by the variant
     * without surfaces (a volume bounded by a surface needs it everywhere). */
    int split = surf;
    for (int k = 0; k < f->nvol; k++)
        split &= f->vols[k].bound == 0;
    /* (Nor when rays reflect: a reflected ray may reach a surface from any block.) */
    split &= !(f->trace && f->trace->bounces > 0);
    int all = 0;
    long nfirst = 0;
    long nb = block_list(g, f, split, &nfirst, &all);
    if (nb < 0)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the image blocks");
    /* Without meshes, the ray tracer or a volume bounded by a surface, the blocks that meet
     * one volume alone (and no surface's bounds) are cast by the variant of one volume. */
    vol_group grp[VV_MAX_VOLUMES];
    int ngrp = 0, bound = 0;
    for (int k = 0; k < f->nvol; k++)
        bound |= f->vols[k].bound != 0;
    long rest0 = split ? nfirst : 0;
    if (!nvol1 && !mesh && !f->trace && !bound && (split || !surf) &&
        (ngrp = one_volume_groups(g, f, tiles_x, rest0, &nb, &rest0, grp)) < 0)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the image blocks");
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, g->blocks_buf);
    glBufferData(GL_SHADER_STORAGE_BUFFER,
                 (GLsizeiptr)((nb > 0 ? (size_t)nb : 1) * sizeof(uint32_t)),
                 ngrp > 0 ? g->gblocks : g->blocks, GL_STREAM_DRAW);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 5, g->blocks_buf);
    if (!all) {
        /* The pixels of no block: clear, with no label. */
        static const uint32_t none[2] = {VV_OUTLINE_NONE, 0};
        glClearTexImage(g->image, 0, GL_RGBA, GL_FLOAT, NULL);
        if (v.labels == 3)
            glClearTexImage(g->ids_image, 0, GL_RG_INTEGER, GL_UNSIGNED_INT, none);
    }
    if (f->gradients && g->grad_atlas)
        /* The last frame's feedback (still in the array) says which leaves the rays
         * reach; a leaf whose own brick went in since then draws level 0 now. */
        v.grad = feedback && !coarse_reached(f, feedback, f->frame - 1) ? 1 : 2;
    if (f->trace && (rc = shadow_pass(g, f, &v, tiles_x, csg_at, f->shadow_ms, err)) != VV_OK)
        return rc;
    rc = cast_all(g, f, &v, parc, tiles_x, csg_at, nfirst, nb, split, grp, ngrp, rest0, fb_bytes,
                  gpu_ms, err);
    uint32_t *fb_out = feedback; /* still to be read back */
    if (rc == VV_OK && v.grad != 0 && feedback) {
        /* Which leaves the rays reached decides whether GRAD 1 was enough. */
        if ((rc = read_back(g, fb_bytes, NULL, NULL, feedback, err)) != VV_OK)
            return rc;
        fb_out = NULL;
        int coarse = coarse_reached(f, feedback, f->frame);
        if (coarse == 1 && v.grad == 1 && f->draft && f->unshaded) {
            /* Only holes: a draft frame stays as it is (the caller loads them and draws
             * again). */
            *f->unshaded = 1;
        } else if (coarse && v.grad == 1) {
            /* A ray reached a leaf of coarser data, which GRAD 1 leaves unshaded: the frame
             * again with central differences there (the rays reach the same leaves: up to
             * the first coarser one both passes accumulate the same). */
            double first = gpu_ms ? *gpu_ms : 0;
            v.grad = 2;
            rc = cast_all(g, f, &v, parc, tiles_x, csg_at, nfirst, nb, split, grp, ngrp,
                          rest0, fb_bytes, gpu_ms, err);
            if (gpu_ms)
                *gpu_ms += first;
            fb_out = feedback;
        }
    }
    if (rc == VV_OK)
        rc = read_back(g, fb_bytes, rgba_out, f->ids_out, fb_out, err);
    return rc;
}
