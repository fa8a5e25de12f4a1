#version 450
// Stackless ray caster over the per-frame rope octree (docs/ALGORITHMS.md, "Rope octree,
// stackless traversal"). One invocation per pixel: find the entry leaf once, sample each
// leaf's brick from entry to exit, follow the exit face's rope. The CPU reference (render_reference.c) mirrors every step.

// One vector of llvmpipe's lanes (eight invocations) per block of 4 x 2 pixels, 32 blocks per
// work group: the blocks that rays can draw in, listed by render_gl.c (block_list) as
// x | y << 16, ~0 for none.
layout(local_size_x = 256) in;
layout(std430, binding = 5) readonly buffer Blocks { uint blocks[]; };

layout(std430, binding = 2) buffer Feedback { uint feedback[]; };
layout(std430, binding = 3) readonly buffer Labels { vec4 lut[]; }; // per id: rgb, opacity
layout(rgba32f, binding = 0) uniform writeonly image2D out_image;
layout(r32f, binding = 1) uniform writeonly image2D ids_image; // outline mode
uniform sampler3D atlas;
uniform sampler3D grad_atlas; // packed gradients of level-0 bricks, when stored
uniform float gradient_scale; // magnitude byte 1.0 -> value units per voxel
uniform usampler3D label_atlas; // label, label2 per voxel; nearest, exact ids
uniform int label_comp;         // the pair component drawn: 0 label, 1 label2
uniform float tint;
uniform vec3 compare_colors[4]; // agree, only A, only B, different ids

uniform mat4 w2v;    // world to level-0 voxel coordinates (affine)
uniform mat3 g2w;    // voxel-space gradient to world axes (transpose of w2v's linear part)
uniform vec3 vol_dims;
uniform int brick_apron, slot_edge, cell_edge;
uniform ivec3 atlas_slots;
uniform vec3 atlas_texels;
// MODE (0 dvr, 1 mip, 2 iso, 3 boundary) and SHADING are compiled in (render_gl.c prepends
// them), so that the inner loop carries no mode branches.
#ifndef MODE
#define MODE 0
#endif
#ifndef SHADING
#define SHADING 1
#endif
// LABELS: 0 none, 1 label surfaces, 2 tint, 3 outline, 4 mask, 5 compare (vv_label_mode).
#ifndef LABELS
#define LABELS 0
#endif
// CUTS: 1 when there are cuts. On llvmpipe a loop runs its body once even when no lane
// enters it, so a cut loop of no cuts would still cost its reads at every sample.
#ifndef CUTS
#define CUTS 1
#endif
// GRAD: 0 central differences, 1 the stored gradients at level 0 and none on coarser data, 2
// stored at level 0 and central differences on coarser data.
#ifndef GRAD
#define GRAD 0
#endif
// SPEC_INT: the specular exponent is whole (shin_int), raised by squaring.
#ifndef SPEC_INT
#define SPEC_INT 1
#endif
const int mode = MODE;
const int shading = SHADING;
const int labels = LABELS;
uniform float step_vox, ert, iso, type_max;
uniform int jitter;
uniform float ka, kd, ks, shininess;
uniform vec3 bnd;
uniform float view_dep;
uniform int headlight;
uniform vec3 light_dir, light_color;
uniform uint frame;
// PARC (render_parc.c): near and far ray distances per pixel (GL rows run bottom up), as
// depth = world distance / parc_tmax; near 1 = no cell on this ray.
uniform int parc;
uniform sampler2D parc_near, parc_far;
uniform float parc_tmax;
// Brute force: empty leaves are sampled like uniform ones and bricks are not leapt.
uniform int brute;
// Cuts (vv__cuts): voxel -> cut coordinates, type (0 plane, 1 box, 2 sphere) and keep
// outside, parameters; vv__cut_away() in render_private.h is the same test.
const int MAX_CUTS = 16;
uniform int cut_count;
uniform mat4 cut_m[MAX_CUTS];
uniform ivec2 cut_kind[MAX_CUTS];
uniform vec3 cut_a[MAX_CUTS], cut_b[MAX_CUTS];

bool cut_away(vec3 p)
{
    for (int i = 0; i < cut_count; i++)
        if (cut_removes((cut_m[i] * vec4(p, 1.0)).xyz, cut_kind[i], cut_a[i], cut_b[i]))
            return true;
    return false;
}
uniform uint total_bricks; // feedback[total_bricks] counts the samples taken

const int SLOT_EMPTY = -1;
const int SLOT_UNIFORM = -2;
const float EPS = 1e-3;

// The TF at VV_TF_SIZE points (layer 0), then per octree level L the same with each opacity
// corrected for a step of step_vox * 2^L voxels of level 0 (layer 1 + L; vv__tf_step_rows),
// filtered linearly between points as vv_tf_lookup() interpolates.
uniform sampler1DArray tf_tex;

vec4 tf_row(float v, int row)
{
    float x = clamp(v * (4095.0 / type_max), 0.0, 4095.0);
    return textureLod(tf_tex, vec2((x + 0.5) * (1.0 / 4096.0), float(row)), 0.0);
}

vec4 tf_lookup(float v)
{
    return tf_row(v, 0);
}

// x^shininess: by squaring when the exponent is a whole number up to 255 (SPEC_INT, the
// exponent in shin_int), which on llvmpipe costs a fraction of pow().
uniform int shin_int;

float spec_pow(float x)
{
#if SPEC_INT
    float r = 1.0, b = x;
    for (int e = shin_int; e > 0; e >>= 1) {
        if ((e & 1) != 0)
            r *= b;
        b *= b;
    }
    return r;
#else
    return pow(x, shininess);
#endif
}

// Sampling state of the current leaf: texture coordinate = p * tc_scale + tc_off, clamped to
// the slot; a uniform leaf holds its value instead.
bool leaf_uniform;
bool leaf_level0;
float leaf_value;
uvec2 leaf_pair;
float tc_scale;
vec3 tc_off, tc_lo, tc_hi;
vec3 tx_off; // the same in texels, for exact label fetches
ivec3 tx_lo, tx_hi;

void leaf_setup(Node nd)
{
    leaf_uniform = nd.a.y == SLOT_UNIFORM || nd.a.y == SLOT_EMPTY;
    leaf_value = nd.data.x;
    leaf_pair = uvec2(nd.data.yz);
    leaf_level0 = nd.data.w == 1.0;
    if (leaf_uniform || nd.a.y < 0)
        return;
    int s = nd.a.y;
    vec3 base = vec3(ivec3(s & 255, (s >> 8) & 255, s >> 16) * slot_edge);
    // c = base + A + (p - origin) / w, in normalised texture coordinates.
    tc_scale = 1.0 / nd.data.w;
    vec3 off = base + float(brick_apron) - nd.data.xyz * tc_scale;
    tc_off = off / atlas_texels;
    tc_lo = (base + 0.5) / atlas_texels;
    tc_hi = (base + float(slot_edge) - 0.5) / atlas_texels;
    tx_off = off;
    tx_lo = ivec3(base);
    tx_hi = ivec3(base) + slot_edge - 1;
}

// ---- labels: nearest fetches of exact ids ----

uvec2 pair_texel(ivec3 c)
{
    return texelFetch(label_atlas, clamp(c, tx_lo, tx_hi), 0).rg;
}

uvec2 label_pair(vec3 p)
{
    if (leaf_uniform)
        return leaf_pair;
    return pair_texel(ivec3(floor(p * tc_scale + tx_off)));
}

uint label_at(vec3 p)
{
    uvec2 q = label_pair(p);
    return label_comp != 0 ? q.y : q.x;
}

// Comparison class: 0 none, 1 agree, 2 only A, 3 only B, 4 different ids.
uint compare_class(uint a, uint b)
{
    bool va = lut[a].a > 0.0, vb = lut[b].a > 0.0;
    if (va && vb)
        return a == b ? 1u : 4u;
    return va ? 2u : vb ? 3u : 0u;
}

// What a label surface separates: the label drawn, or the comparison class.
uint key_of(uvec2 q)
{
    if (labels == 5)
        return compare_class(q.x, q.y);
    return label_comp != 0 ? q.y : q.x;
}

vec4 key_color(uint k)
{
    if (labels == 5)
        return k == 0u ? vec4(0.0) : vec4(compare_colors[k - 1u], 1.0);
    return lut[k];
}

// Whether a sample of key k after one of key prev enters a visible surface (65536: a cut
// sample, none).
bool enters(uint k, uint prev)
{
    return k != prev && k != 65536u && key_color(k).a > 0.0;
}

// The key's indicator (1 inside, 0 outside), trilinear over voxel centres of the data level.
float indicator(vec3 p, uint k)
{
    vec3 u = p * tc_scale + tx_off - 0.5;
    vec3 fl = floor(u);
    ivec3 i = ivec3(fl);
    vec3 f = u - fl;
    float s = 0.0;
    for (int c = 0; c < 8; c++) {
        ivec3 d = ivec3(c & 1, (c >> 1) & 1, c >> 2);
        vec3 w = mix(1.0 - f, f, vec3(d));
        if (key_of(pair_texel(i + d)) == k)
            s += w.x * w.y * w.z;
    }
    return s;
}

// Smooth normal of a label surface: a 3x3x3 Sobel gradient of the key's indicator at the 8
// voxel centres around p, blended trilinearly (a 4^3 block of fetches, clamped to the slot),
// in value units like gradient().
vec3 key_normal(vec3 p, uint k)
{
    vec3 u = p * tc_scale + tx_off - 0.5;
    vec3 fl = floor(u);
    ivec3 i0 = ivec3(fl) - 1;
    vec3 f = u - fl;
    float I[64];
    for (int z = 0; z < 4; z++)
        for (int y = 0; y < 4; y++)
            for (int x = 0; x < 4; x++)
                I[x + 4 * y + 16 * z] =
                    key_of(pair_texel(i0 + ivec3(x, y, z))) == k ? 1.0 : 0.0;
    vec3 g = vec3(0.0);
    for (int c = 0; c < 8; c++) {
        ivec3 d = ivec3(c & 1, (c >> 1) & 1, c >> 2);
        ivec3 q = d + 1;
        vec3 w3 = mix(1.0 - f, f, vec3(d));
        vec3 s = vec3(0.0);
        for (int b = -1; b <= 1; b++)
            for (int a = -1; a <= 1; a++) {
                float wt = float((2 - abs(a)) * (2 - abs(b)));
                s.x += wt * (I[(q.x + 1) + 4 * (q.y + a) + 16 * (q.z + b)] -
                             I[(q.x - 1) + 4 * (q.y + a) + 16 * (q.z + b)]);
                s.y += wt * (I[(q.x + a) + 4 * (q.y + 1) + 16 * (q.z + b)] -
                             I[(q.x + a) + 4 * (q.y - 1) + 16 * (q.z + b)]);
                s.z += wt * (I[(q.x + a) + 4 * (q.y + b) + 16 * (q.z + 1)] -
                             I[(q.x + a) + 4 * (q.y + b) + 16 * (q.z - 1)]);
            }
        g += w3.x * w3.y * w3.z * s;
    }
    return g * (type_max / 32.0);
}

// Value (stored units) at level-0 voxel position p in the current leaf.
float sample_leaf(vec3 p)
{
    if (leaf_uniform)
        return leaf_value;
    vec3 c = clamp(p * (tc_scale / atlas_texels) + tc_off, tc_lo, tc_hi);
    return textureLod(atlas, c, 0.0).r * type_max;
}

// The stored gradient (5x5x5 Sobel at level 0): the direction bytes scaled to the magnitude.
vec3 stored_gradient(vec3 p)
{
    vec3 c = clamp(p * (tc_scale / atlas_texels) + tc_off, tc_lo, tc_hi);
    vec4 q = textureLod(grad_atlas, c, 0.0);
    vec3 n = q.rgb * 2.0 - 1.0;
    float n2 = dot(n, n);
    return n2 > 0.0 ? n * (q.a * gradient_scale * inversesqrt(n2)) : vec3(0.0);
}

// Central differences at h = 0.5 voxels of the data's level (within the one-voxel apron):
// sample_leaf() at p +- h along each axis, the texture coordinate computed once.
vec3 central_gradient(vec3 p, float h)
{
    vec3 c = p * (tc_scale / atlas_texels) + tc_off;
    vec3 e = vec3(h * tc_scale) / atlas_texels;
    vec3 ex = vec3(e.x, 0.0, 0.0), ey = vec3(0.0, e.y, 0.0), ez = vec3(0.0, 0.0, e.z);
    return vec3(textureLod(atlas, clamp(c + ex, tc_lo, tc_hi), 0.0).r -
                    textureLod(atlas, clamp(c - ex, tc_lo, tc_hi), 0.0).r,
                textureLod(atlas, clamp(c + ey, tc_lo, tc_hi), 0.0).r -
                    textureLod(atlas, clamp(c - ey, tc_lo, tc_hi), 0.0).r,
                textureLod(atlas, clamp(c + ez, tc_lo, tc_hi), 0.0).r -
                    textureLod(atlas, clamp(c - ez, tc_lo, tc_hi), 0.0).r) *
           (type_max / (2.0 * h));
}

// The gradient where the leaf draws level-0 data with a stored gradient channel, else central
// differences; none in uniform leaves. Both ways cost every lane on llvmpipe, so GRAD picks:
// with GRAD 1 coarser leaves get none, and render_gl.c draws the frame again with GRAD 2 when
// a ray reached one.
vec3 gradient(vec3 p, float h)
{
    if (GRAD == 1)
        return leaf_level0 && !leaf_uniform ? stored_gradient(p) : vec3(0.0);
    if (GRAD == 2 && leaf_level0 && !leaf_uniform)
        return stored_gradient(p);
    if (leaf_uniform)
        return vec3(0.0);
    return central_gradient(p, h);
}

// The ray's light direction L (the headlight's is the view direction V) and unit half
// vector H = (L + V) / |L + V| (zero where L = -V), set once per ray by shade_setup().
vec3 ray_L, ray_H;

void shade_setup(vec3 view)
{
    ray_L = headlight != 0 ? view : light_dir;
    vec3 H = ray_L + view;
    float hn = length(H);
    ray_H = hn > 0.0 ? H / hn : vec3(0.0);
}

// Blinn-Phong, two-sided, with the headlight (L = H = V) or the world's light; no shading
// where the gradient vanishes.
vec3 shade(vec3 rgb, vec3 g)
{
    vec3 gw = g2w * g;
    float g2 = dot(gw, gw), gmin = 1e-6 * type_max;
    if (shading == 0 || g2 < gmin * gmin)
        return rgb;
    float inv = inversesqrt(g2);
    float d = abs(dot(gw, ray_L)) * inv;
    float dh = abs(dot(gw, ray_H)) * inv;
    return (rgb * (ka + kd * d) + vec3(ks * spec_pow(dh))) * light_color;
}

// What a visible DVR or boundary sample of TF colour c adds: its colour, shaded, and its
// opacity, boundary enhanced (scaled before the step correction) in mode 3.
vec4 dvr_sample(vec4 c, vec3 p, float h, float dt, vec3 view)
{
    vec3 g = shading != 0 || mode == 3 ? gradient(p, h) : vec3(0.0);
    if (mode == 3) {
        vec3 gw = g2w * g;
        float gl = length(gw);
        float gm = min(length(g) / (0.25 * type_max), 1.0);
        float vd = gl > 1e-6 * type_max ? 1.0 - abs(dot(gw / gl, view)) : 1.0;
        c.a = min(c.a * (bnd.x + bnd.y * pow(gm, bnd.z)) * pow(vd, view_dep), 1.0);
    }
    return vec4(shade(c.rgb, g), mode == 3 ? 1.0 - pow(1.0 - c.a, dt) : c.a);
}

void main()
{
    uint code = blocks[gl_GlobalInvocationID.x >> 3], lane = gl_GlobalInvocationID.x & 7u;
    ivec2 px = ivec2(code & 0xffffu, code >> 16) * ivec2(4, 2) + ivec2(lane & 3u, lane >> 2);
    if (code == 0xffffffffu || px.x >= image_size.x || px.y >= image_size.y)
        return;
    vec3 o, d;
    camera_ray(px, o, d);
    // Level-0 voxel space: origin and unit direction; t counts voxels along the ray.
    vec3 vo = (w2v * vec4(o, 1.0)).xyz;
    vec3 vl = mat3(w2v) * d;
    vec3 vu = normalize(vl);
    vec3 view = -d;
    shade_setup(view);
    vec4 acc = vec4(0.0);
    float t0, t1;
    bool miss = !ray_box(vo, vu, vec3(0.0), vol_dims, t0, t1) || t1 <= max(t0, 0.0);
    float pn = 0.0;
    if (parc != 0 && !miss) {
        ivec2 q = ivec2(px.x, image_size.y - 1 - px.y);
        float zn = texelFetch(parc_near, q, 0).r;
        float sc = parc_tmax * length(vl); // world distance -> voxel t
        pn = zn * sc;
        t1 = min(t1, texelFetch(parc_far, q, 0).r * sc);
        miss = zn >= 1.0 || t1 <= max(max(t0, 0.0), pn);
    }
    if (miss) {
        imageStore(out_image, px, acc);
        if (labels == 3)
            imageStore(ids_image, px, vec4(-1.0));
        return;
    }
    t0 = max(t0, 0.0);
    float dt = step_vox;
    float t = t0 + (jitter != 0 ? dt * jitter_hash(uint(px.x), uint(px.y)) : 0.0);
    // PARC: the first sample of the same grid at or after the near distance.
    if (parc != 0 && t < pn)
        t += ceil((pn - t) / dt) * dt;
    float vmax = 0.0;
    bool hit = false;
    uint prev_key = 65536u; // surfaces: the key of the previous sample (none yet)
    float first_id = -1.0;  // outline: the first visible label along the ray
    uint nsamples = 0u;
    float rb0, rb1;
    vec4 rootb = node_box(0);
    ray_box(vo, vu, rootb.xyz, rootb.xyz + rootb.w, rb0, rb1);
    float tcur = max(max(t0, rb0), parc != 0 ? pn : 0.0);
    int n = descend(0, vo + vu * (tcur + EPS));
    // Exit distances by multiplication: the far face of each axis and 1 / direction (a huge
    // number where the ray is parallel to the axis, so that axis never wins).
    vec3 dsel = vec3(greaterThanEqual(vu, vec3(0.0)));
    vec3 vinv = vec3(vu.x != 0.0 ? 1.0 / vu.x : 1e30, vu.y != 0.0 ? 1.0 / vu.y : 1e30,
                     vu.z != 0.0 ? 1.0 / vu.z : 1e30);
    int row = 1; // TF row of the current sampling step (level 0)
    for (int guard = 0; guard < 65536; guard++) {
        Node nd = node_at(n);
        // The first axis (x, y, z) of the nearest exit wins ties.
        vec3 tv = (nd.box.xyz + dsel * nd.box.w - vo) * vinv;
        float tx = min(tv.x, min(tv.y, tv.z));
        int fa = tv.x <= tv.y && tv.x <= tv.z ? 0 : tv.y <= tv.z ? 1 : 2;
        int face = tx < 1e29 ? 2 * fa + int(vu[fa] > 0.0) : -1;
        tx = max(tx, tcur);
        float te = min(tx, t1);
        if (nd.a.z >= 0 && acc.a < ert)
            feedback[nd.a.z] = frame;
        leaf_setup(nd);
        if (nd.a.y == SLOT_EMPTY && brute == 0) {
            if (t < te)
                t += ceil((te - t) / dt) * dt;
            prev_key = 65536u; // nothing visible in between
        } else {
            float h = 0.5 * (nd.a.y < 0 ? 1.0 : nd.data.w);
            // Sample in voxels of the data's level (progressive frames draw coarse data).
            if (nd.a.y >= 0) {
                dt = step_vox * nd.data.w;
                row = 1 + min(int(round(log2(nd.data.w))), 15); // VV_TF_LEVEL_ROWS rows
            }
            float cell = float(cell_edge) * nd.data.w, inv_cell = 1.0 / cell, inv_dt = 1.0 / dt;
            bool leap = nd.a.y >= 0 && cell_edge > 0;
            // Along the ray: cell coordinates cq0 + cqu t, and the exit of cell ci at the
            // smallest of ct0 + ci ctc.
            vec3 cq0 = (vo - nd.data.xyz) * inv_cell, cqu = vu * inv_cell;
            vec3 ct0 = (nd.data.xyz + dsel * cell - vo) * vinv, ctc = cell * vinv;
            while (t < te) {
                // Empty-space leaping inside the brick: a 4x4x4 grid of cells whose value
                // range the TF makes transparent is crossed without sampling, in a loop of its
                // own so that the lanes that leap do not carry the sampling code with them.
                while (leap && t < te) {
                    ivec3 ci = clamp(ivec3(floor(cq0 + cqu * t)), ivec3(0), ivec3(3));
                    int bit = ci.x + 4 * ci.y + 16 * ci.z;
                    uint bits = uint(bit < 32 ? nd.r1.z : nd.r1.w);
                    if (((bits >> uint(bit & 31)) & 1u) != 0u)
                        break;
                    vec3 tcv = ct0 + vec3(ci) * ctc;
                    float tc = min(min(tcv.x, min(tcv.y, tcv.z)), te);
                    t += max(ceil((tc - t) * inv_dt), 1.0) * dt;
                    // Label surfaces leap over cells of hidden ids only: what follows is
                    // entered from a hidden id.
                    if (labels == 1 || labels == 5)
                        prev_key = 65536u;
                }
                if (t >= te)
                    break;
                vec3 p = vo + vu * t;
                nsamples++;
                if (CUTS != 0 && cut_away(p)) {
                    prev_key = 65536u; // a cut face: what follows is entered anew
                    t += dt;
                    continue;
                }
                if (labels == 1 || labels == 5) {
                    // Label surfaces: a sample whose key differs from the previous one's
                    // enters a new surface; a visible one is composited at its opacity. The
                    // samples that enter none take the key alone, in a loop of their own, so
                    // that on llvmpipe the lanes pay for the normal together (a cut sample
                    // reads as key 65536: what follows it is entered anew).
                    uint k = key_of(label_pair(p));
                    while (!enters(k, prev_key) && t + dt < te) {
                        prev_key = k;
                        t += dt;
                        p = vo + vu * t;
                        nsamples++;
                        k = CUTS != 0 && cut_away(p) ? 65536u : key_of(label_pair(p));
                    }
                    bool entered = enters(k, prev_key);
                    prev_key = k;
                    if (entered) {
                        vec4 c = key_color(k);
                        vec3 g = vec3(0.0);
                        if (shading != 0) {
                            // The normal where the smoothed indicator crosses 1/2, so
                            // that it does not depend on where the sample fell.
                            vec3 ps = p;
                            float a0 = t - dt, b0 = t;
                            if (indicator(p, k) >= 0.5 &&
                                indicator(vo + vu * a0, k) < 0.5) {
                                for (int it = 0; it < 6; it++) {
                                    float mid = 0.5 * (a0 + b0);
                                    if (indicator(vo + vu * mid, k) >= 0.5)
                                        b0 = mid;
                                    else
                                        a0 = mid;
                                }
                                ps = vo + vu * b0;
                            }
                            g = key_normal(ps, k);
                        }
                        acc = over(acc, vec4(shade(c.rgb, g), c.a));
                        if (acc.a >= ert)
                            break;
                    }
                    t += dt;
                    continue;
                }
                if (labels == 3) {
                    if (first_id < 0.0) {
                        uint id = label_at(p);
                        if (lut[id].a > 0.0)
                            first_id = float(id);
                    }
                    // The scan is done; the ray goes on for the first visible label only.
                    if (hit || acc.a >= ert) {
                        if (first_id >= 0.0)
                            break;
                        t += dt;
                        continue;
                    }
                }
                if (labels == 0 && (mode == 0 || mode == 3) && (shading != 0 || mode == 3)) {
                    // Transparent samples take the value and the TF alone, in a loop of their
                    // own, so that on llvmpipe only samples that show pay for the gradient and
                    // the shading. The same samples as below, cut ones counted transparent.
                    float v = sample_leaf(p);
                    vec4 c = tf_row(v, mode == 3 ? 0 : row);
                    while (c.a <= 0.0 && t + dt < te) {
                        t += dt;
                        p = vo + vu * t;
                        nsamples++;
                        v = sample_leaf(p);
                        c = tf_row(v, mode == 3 ? 0 : row);
                        if (CUTS != 0 && cut_away(p))
                            c.a = 0.0;
                    }
                    if (c.a > 0.0) {
                        acc = over(acc, dvr_sample(c, p, h, dt, view));
                        if (acc.a >= ert)
                            break;
                    }
                    t += dt;
                    continue;
                }
                bool keep = true;
                vec4 lc = vec4(0.0);
                if (labels == 2 || labels == 4) {
                    lc = lut[label_at(p)];
                    keep = labels == 2 || lc.a > 0.0;
                }
                float v = sample_leaf(p);
                if (mode == 1) {
                    if (keep)
                        vmax = max(vmax, v);
                } else if (mode == 2) {
                    if (v >= iso && keep) {
                        float lo = t - dt, hi = t;
                        for (int k = 0; k < 8; k++) {
                            float mid = 0.5 * (lo + hi);
                            if (sample_leaf(vo + vu * mid) >= iso)
                                hi = mid;
                            else
                                lo = mid;
                        }
                        vec3 ph = vo + vu * hi;
                        vec4 c = tf_lookup(iso);
                        if (labels == 2 && lc.a > 0.0)
                            c.rgb = mix(c.rgb, lc.rgb, tint * lc.a);
                        acc = vec4(shade(c.rgb, gradient(ph, h)), 1.0);
                        hit = true;
                        if (labels != 3 || first_id >= 0.0)
                            break;
                    }
                } else {
                    vec4 c = tf_row(v, mode == 3 ? 0 : row);
                    if (labels == 2 && lc.a > 0.0)
                        c.rgb = mix(c.rgb, lc.rgb, tint * lc.a);
                    if (!keep)
                        c.a = 0.0;
                    if (c.a > 0.0) {
                        acc = over(acc, dvr_sample(c, p, h, dt, view));
                        if (acc.a >= ert && (labels != 3 || first_id >= 0.0))
                            break;
                    }
                }
                t += dt;
            }
        }
        bool done = (hit || acc.a >= ert) && (labels != 3 || first_id >= 0.0);
        if (done || tx >= t1 || face < 0)
            break;
        int M = face < 4 ? nd.r0[face] : nd.r1[face - 4];
        if (M < 0)
            break;
        tcur = tx;
        n = descend(M, vo + vu * (tcur + EPS));
    }
    if (mode == 1)
        acc = vmax > 0.0 ? vec4(tf_lookup(vmax).rgb, 1.0) : vec4(0.0);
    if (nsamples > 0u)
        atomicAdd(feedback[total_bricks], nsamples);
    imageStore(out_image, px, acc);
    if (labels == 3)
        imageStore(ids_image, px, vec4(first_id));
}
