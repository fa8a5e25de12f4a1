#version 450
// The ray caster of every frame: a world of any number of volumes, each with its own
// placement, working set (a rope octree), TF, label table, shading and cuts, and the world's
// functionally defined surfaces (docs/ALGORITHMS.md, "Rope octree, stackless traversal" and
// "Many volumes"). A single volume is a world of one.
//
// One invocation per pixel. The ray's entry and exit distances of each volume box (among the
// volumes listed for its 16 x 16 tile) are sorted by entry; they cut the ray into segments.
// Where one volume alone holds the ray, the segment is cast as a single volume: find the
// entry leaf once, sample each leaf's brick from entry to exit, leap over empty cells, follow
// the exit face's rope (march()). Where several volumes or a surface overlap, the segment is
// sampled on one grid as fine as the finest of them; at each sample every volume finds its
// leaf through the ropes, the highest priority's visible samples win and equal priorities
// blend (overlap()). The CPU reference (render_reference.c) mirrors every step.

// One vector of llvmpipe's lanes (eight invocations) per block of 4 x 2 pixels, 32 blocks per
// work group (a 16 x 16 tile): the blocks that rays can draw in, listed by render_gl.c
// (block_list) as x | y << 16, ~0 for none.
layout(local_size_x = 256) in;
layout(std430, binding = 5) readonly buffer Blocks { uint blocks[]; };
uniform uint block0; // this dispatch's first entry of the list

// Per volume (std140, a uniform block of VV_MAX_VOLUMES; vv__gl_vol in render_gl.c).
struct Vol {
    mat4 w2v;    // world -> level-0 voxel coordinates
    mat4 g2w;    // voxel-space gradient -> world axes (upper 3 x 3)
    vec4 dims;   // voxels; w: type_max
    vec4 shade;  // ka, kd, ks, shininess
    vec4 light;  // direction towards the light (world); w: 1 for a headlight
    vec4 lcolor; // light colour times intensity; w: stored gradient magnitude scale
    ivec4 a;     // root node, first TF row, priority, shading on
    ivec4 b;     // first cut, cuts, bounding surface + 1 (0 none), label table offset
    ivec4 c;     // whole specular exponent (-1: none), -, label mode on, -
};
layout(std140, binding = 0) uniform Vols { Vol vols[VV_MAX_VOLUMES]; };

struct Cut {
    mat4 m;      // voxel -> cut coordinates
    ivec4 kind;  // type (0 plane, 1 box, 2 sphere), keep outside
    vec4 a, b;
};
layout(std430, binding = 4) readonly buffer Cuts { Cut cuts[]; };

layout(std430, binding = 2) buffer Feedback { uint feedback[]; };
// Per label table: 65536 rgba (ids below 65536), then a header (x: the span count, as bits)
// and per span 2 entries: (lo, hi, what it sets: 1 rgb, 2 opacity, as bits), rgba.
layout(std430, binding = 3) readonly buffer Labels { vec4 lut[]; };
// Per 16 x 16 tile (tiles_x across): the volumes whose boxes its pixels can see, as prefix
// offsets (tiles + 1 of them) followed by the volume indices.
layout(std430, binding = 6) readonly buffer Tiles { uint tiles[]; };
// Surfaces (vv_csg): per surface 20 floats (rgb, opacity, ka, kd, ks, shininess, bounds
// min, max, first op, ops, hidden, reflectance), then per quadric 12 (10 coefficients, first
// perturbation, perturbations), per perturbation 2 (f, quadric), per op 2 (opcode, argument).
layout(std430, binding = 7) readonly buffer Csg { float csg[]; };
layout(rgba32f, binding = 0) uniform writeonly image2D out_image;
layout(rg32ui, binding = 1) uniform writeonly uimage2D ids_image; // outline mode
uniform sampler3D atlas;
uniform sampler3D grad_atlas; // packed gradients of level-0 bricks, when stored
uniform usampler3D label_atlas; // label, label2 per voxel; nearest, exact ids
uniform int label_comp;         // the pair component drawn: 0 label, 1 label2
uniform float tint;
uniform vec3 compare_colors[4]; // agree, only A, only B, different ids
uniform int nvol, tiles_x;
uniform int brick_apron, slot_edge, cell_edge;
uniform vec3 atlas_texels;
uniform int nsurf, csg_quad0, csg_pert0, csg_op0;
uniform float surf_step;       // sample distance where only surfaces are (world units)
uniform int surf_headlight;    // surface shading: the first volume's light or a headlight
uniform vec3 surf_light, surf_lcolor;
// MODE (0 dvr, 1 mip, 2 iso, 3 boundary) and SHADING (0 no volume shades, 1 some, 2 all) are
// compiled in (render_gl.c prepends them), so that the inner loop carries no mode branches.
#ifndef MODE
#define MODE 0
#endif
#ifndef SHADING
#define SHADING 1
#endif
// LABELS: 0 none, 1 label surfaces, 2 tint, 3 outline, 4 mask, 5 compare (vv_label_mode),
// for the volumes that have labels (Vol.c.z, or all of them with LAB_ALL); the others draw
// their scan.
#ifndef LABELS
#define LABELS 0
#endif
#ifndef LAB_ALL
#define LAB_ALL 0
#endif
// CUTS: 1 when some volume has cuts. On llvmpipe a loop runs its body once even when no lane
// enters it, so a cut loop of no cuts would still cost its reads at every sample.
#ifndef CUTS
#define CUTS 1
#endif
// GRAD: 0 central differences, 1 the stored gradients at level 0 and none on coarser data, 2
// stored at level 0 and central differences on coarser data (every volume has them).
#ifndef GRAD
#define GRAD 0
#endif
// SPEC_INT: every specular exponent is whole (Vol.c.x), raised by squaring.
#ifndef SPEC_INT
#define SPEC_INT 1
#endif
// NVOL1: the rays meet one volume only, one_vol (no tile lists, no overlaps): a world of one
// volume and no surfaces, or the blocks of a world whose tiles list that volume alone.
// WSURF: the world has surfaces.
#ifndef NVOL1
#define NVOL1 0
#endif
uniform int one_vol;
#ifndef WSURF
#define WSURF 0
#endif
// TRIM: a volume the ray takes in drops the empty runs at either end of its box along the
// ray (worlds of large volumes; each one costs its walks on llvmpipe, whatever they skip).
#ifndef TRIM
#define TRIM 0
#endif
// WMESH: the world has meshes (a hierarchy of boxes over their triangles, render_mesh.c).
#ifndef WMESH
#define WMESH 0
#endif
// TRACE: the ray tracer (render_trace.c): every light, shadows from the transmittance grid,
// reflections. SHADOW_PASS: this program fills that grid, one front of planes per dispatch.
#ifndef TRACE
#define TRACE 0
#endif
#ifndef SHADOW_PASS
#define SHADOW_PASS 0
#endif
const int mode = MODE;
const int shading = SHADING;
const int labels = LABELS;
uniform float step_vox, ert, iso;
uniform int jitter;
uniform vec3 bnd;
uniform float view_dep;
uniform uint frame;
// PARC (render_parc.c): near and far world distances per pixel (GL rows run bottom up), as
// depth = distance / parc_tmax; near 1 = no cell on this ray.
uniform int parc;
uniform sampler2D parc_near, parc_far;
uniform float parc_tmax;
// Sort-last (render_frame.c, vv_render_settings.clip): the ray's segment inside this world
// box, on the grid of the whole ray.
uniform int clip_on;
uniform vec3 clip_lo, clip_hi;
// Brute force: empty leaves are sampled like uniform ones and bricks are not leapt.
uniform int brute;
uniform uint total_bricks; // feedback[total_bricks] counts the samples taken

const int SLOT_EMPTY = -1;
const int SLOT_UNIFORM = -2;
const float EPS = 1e-3;
const int MAXA = 16; // volumes one ray takes part in (the nearest by entry)
const int MAXS = 8;

// The ray: origin, unit direction and -direction (world).
vec3 ray_o, ray_d, ray_view;

// The volume being sampled (vol_use()), and the ray's light direction L (the headlight's is
// the view direction V) and unit half vector H = (L + V) / |L + V| (zero where L = -V) for it.
Vol V;
vec3 ray_L, ray_H;
bool lab_on; // the volume draws the label mode

void vol_use(int v, vec3 view)
{
#if NVOL1
    // One volume: its record stays uniform across the lanes (on llvmpipe a record read with
    // an index that differs per lane would be a gather at every use).
    V = vols[one_vol];
#else
    V = vols[v];
#endif
    ray_L = V.light.w != 0.0 ? view : V.light.xyz;
    vec3 H = ray_L + view;
    float hn = length(H);
    ray_H = hn > 0.0 ? H / hn : vec3(0.0);
    lab_on = labels != 0 && (LAB_ALL != 0 || V.c.z != 0);
}

bool cut_away(vec3 p)
{
    for (int k = 0; k < V.b.y; k++) {
        Cut c = cuts[V.b.x + k];
        if (cut_removes((c.m * vec4(p, 1.0)).xyz, c.kind.xy, c.a.xyz, c.b.xyz))
            return true;
    }
    return false;
}

// The TF at VV_TF_SIZE points (row V.a.y), then per octree level L the same with each opacity
// corrected for a step of step_vox * 2^L voxels of level 0 (row V.a.y + 1 + L;
// vv__tf_step_rows), filtered linearly between points as vv_tf_lookup() interpolates.
uniform sampler1DArray tf_tex;

vec4 tf_row(float v, int row)
{
    float x = clamp(v * (4095.0 / V.dims.w), 0.0, 4095.0);
    return textureLod(tf_tex, vec2((x + 0.5) * (1.0 / 4096.0), float(V.a.y + row)), 0.0);
}

vec4 tf_lookup(float v)
{
    return tf_row(v, 0);
}

// x^shininess: by squaring when the exponent is a whole number up to 255 (SPEC_INT), which on
// llvmpipe costs a fraction of pow().
float spec_pow(float x)
{
#if SPEC_INT
    float r = 1.0, b = x;
    for (int e = V.c.x; e > 0; e >>= 1) {
        if ((e & 1) != 0)
            r *= b;
        b *= b;
    }
    return r;
#else
    return pow(x, V.shade.w);
#endif
}

#if TRACE || SHADOW_PASS
// ---- the ray tracer's lights and shadow grid (vv__trace in render_private.h) ----
uniform int ntl;           // lights; 0: a headlight, no shadows
uniform vec4 tl_v[8];      // direction towards the light, or its position; w: 1 point light
uniform vec3 tl_c[8];      // colour times intensity
uniform vec3 tl_att[8];    // point lights: 1 / (c + l d + q d^2)
uniform int tr_shadows;
uniform vec3 sg_lo;        // grid point (i, j, k) at sg_lo + sg_h (i, j, k)
uniform float sg_h;
uniform ivec3 sg_n;
#endif
#if TRACE
uniform sampler3D shadow_tex; // the lights' grids stacked along z
uniform int tr_bounces;
uniform vec3 tr_bg;
uniform float tr_eps;
uniform int all_first;        // the tile list of every volume, for reflected rays

// Transmittance towards light l at world point x (trilinear; 1 off the grid;
// vv__trace_shadow()).
float shadow_at(int l, vec3 x)
{
    vec3 u = (x - sg_lo) / sg_h;
    if (any(lessThan(u, vec3(0.0))) || any(greaterThan(u, vec3(sg_n - 1))))
        return 1.0;
    vec3 tc = (u + 0.5) / vec3(sg_n);
    tc.z = (u.z + 0.5 + float(l * sg_n.z)) / float(sg_n.z * ntl);
    return textureLod(shadow_tex, tc, 0.0).r;
}

// Blinn-Phong, both sides, with every light and its shadow (vv__trace_lit()).
vec3 trace_lit(vec3 rgb, vec3 n, vec3 view, vec4 k, vec3 x, bool hard)
{
    vec3 o = rgb * k.x;
    bool oriented = n != vec3(0.0);
    for (int l = 0; l < max(ntl, 1); l++) {
        vec3 L = view, col = vec3(1.0);
        float att = 1.0;
        if (ntl > 0) {
            col = tl_c[l];
            if (tl_v[l].w != 0.0) {
                vec3 dl = tl_v[l].xyz - x;
                float dd = length(dl);
                if (dd <= 0.0)
                    continue;
                L = dl / dd;
                float q = tl_att[l].x + tl_att[l].y * dd + tl_att[l].z * dd * dd;
                att = q > 0.0 ? 1.0 / q : 1.0;
            } else {
                L = tl_v[l].xyz;
            }
        }
        float d = 1.0, sp = 0.0, nl = 0.0;
        if (oriented) {
            nl = dot(n, L);
            d = abs(nl);
            vec3 H = L + view;
            float hn = length(H);
            sp = hn > 0.0 ? k.z * pow(abs(dot(n, H) / hn), k.w) : 0.0;
        }
        float S = 1.0;
        if (tr_shadows != 0 && ntl > 0)
            S = shadow_at(l, hard && oriented ? x + n * ((nl >= 0.0 ? 1.75 : -1.75) * sg_h)
                                              : x + L * sg_h);
        o += S * att * col * (rgb * k.y * d + sp);
    }
    return o;
}

// Where the volume samples being shaded lie (world), and whether on a surface.
vec3 samp_w;
bool samp_hard;
#define AT(tw, hard_) samp_w = ray_o + ray_d * (tw); samp_hard = hard_;
#else
#define AT(tw, hard_)
#endif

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
    leaf_pair = floatBitsToUint(nd.data.yz);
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

// The default colour of ids past 16 bits: a hue from an integer hash (vv_label_palette).
vec3 hash_colour(uint id)
{
    uint x = id;
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    float h = float(x >> 8) / 16777216.0 * 6.0;
    float s = (x & 1u) != 0u ? 0.55 : 0.85, v = (x & 2u) != 0u ? 0.78 : 0.96;
    int i = int(h);
    float f = h - float(i), p = v * (1.0 - s), q = v * (1.0 - s * f),
          t = v * (1.0 - s * (1.0 - f));
    vec3 c[6] = vec3[6](vec3(v, t, p), vec3(q, v, p), vec3(p, v, t), vec3(p, q, v),
                        vec3(t, p, v), vec3(v, p, q));
    return c[i % 6];
}

// A label's colour and opacity in the volume's table.
vec4 label_rgba(uint id)
{
    int base = V.b.w;
    if (id < 65536u)
        return lut[base + int(id)];
    int n = int(floatBitsToUint(lut[base + 65536].x));
    int lo = 0, hi = n;
    while (lo < hi) { // the first span that ends at or past id
        int m = (lo + hi) >> 1;
        if (floatBitsToUint(lut[base + 65537 + 2 * m].y) < id)
            lo = m + 1;
        else
            hi = m;
    }
    vec4 c = vec4(hash_colour(id), 1.0);
    if (lo < n) {
        uvec4 h = floatBitsToUint(lut[base + 65537 + 2 * lo]);
        if (h.x <= id) {
            vec4 o = lut[base + 65538 + 2 * lo];
            if ((h.z & 1u) != 0u)
                c.rgb = o.rgb;
            if ((h.z & 2u) != 0u)
                c.a = o.a;
        }
    }
    return c;
}

// Comparison class: 0 none, 1 agree, 2 only A, 3 only B, 4 different ids.
uint compare_class(uint a, uint b)
{
    bool va = label_rgba(a).a > 0.0, vb = label_rgba(b).a > 0.0;
    if (va && vb)
        return a == b ? 1u : 4u;
    return va ? 2u : vb ? 3u : 0u;
}

// What a label surface separates: the label drawn, or the comparison class; y is 1 only in
// KEY_NONE, the key of no sample (a cut one, or none yet), which no id can equal.
const uvec2 KEY_NONE = uvec2(0u, 1u);

uvec2 key_of(uvec2 q)
{
    if (labels == 5)
        return uvec2(compare_class(q.x, q.y), 0u);
    return uvec2(label_comp != 0 ? q.y : q.x, 0u);
}

vec4 key_color(uvec2 k)
{
    if (labels == 5)
        return k.x == 0u ? vec4(0.0) : vec4(compare_colors[k.x - 1u], 1.0);
    return label_rgba(k.x);
}

// Whether a sample of key k after one of key prev enters a visible surface.
bool enters(uvec2 k, uvec2 prev)
{
    return k != prev && k != KEY_NONE && key_color(k).a > 0.0;
}

// The key's indicator (1 inside, 0 outside), trilinear over voxel centres of the data level.
float indicator(vec3 p, uvec2 k)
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

// Smooth normal of a label surface: central differences, one voxel either side, of the key's
// indicator (trilinear over voxel centres), in value units like gradient(). The six trilinear
// values share their texels: the 2^3 cell around p and, along each axis, the 2 x 2 faces one
// voxel beyond it on either side, 32 fetches in all (clamped to the slot; render_reference.c
// takes the six values themselves: the same up to rounding). A 4^3 Sobel blended trilinearly
// (64 fetches) made the quick start's label frame 1.7 times the DVR frame on llvmpipe.
float key_in(ivec3 c, uvec2 k)
{
    return key_of(pair_texel(c)) == k ? 1.0 : 0.0;
}

// The difference along axis e at the line of the cell through voxel c, whose values there
// are lo (at c) and hi (at c + e): we (hi - in(c - e)) + fe (in(c + 2e) - lo).
float key_line(ivec3 c, ivec3 e, float lo, float hi, float we, float fe, uvec2 k)
{
    return we * (hi - key_in(c - e, k)) + fe * (key_in(c + 2 * e, k) - lo);
}

vec3 key_normal(vec3 p, uvec2 k)
{
    vec3 u = p * tc_scale + tx_off - 0.5;
    vec3 fl = floor(u);
    ivec3 i = ivec3(fl);
    vec3 f = u - fl, w = 1.0 - f;
    const ivec3 X = ivec3(1, 0, 0), Y = ivec3(0, 1, 0), Z = ivec3(0, 0, 1);
    // The cell's voxels: cXYZ.
    float c000 = key_in(i, k), c100 = key_in(i + X, k), c010 = key_in(i + Y, k),
          c110 = key_in(i + X + Y, k), c001 = key_in(i + Z, k), c101 = key_in(i + X + Z, k),
          c011 = key_in(i + Y + Z, k), c111 = key_in(i + X + Y + Z, k);
    vec3 g;
    g.x = w.y * w.z * key_line(i, X, c000, c100, w.x, f.x, k) +
          f.y * w.z * key_line(i + Y, X, c010, c110, w.x, f.x, k) +
          w.y * f.z * key_line(i + Z, X, c001, c101, w.x, f.x, k) +
          f.y * f.z * key_line(i + Y + Z, X, c011, c111, w.x, f.x, k);
    g.y = w.x * w.z * key_line(i, Y, c000, c010, w.y, f.y, k) +
          f.x * w.z * key_line(i + X, Y, c100, c110, w.y, f.y, k) +
          w.x * f.z * key_line(i + Z, Y, c001, c011, w.y, f.y, k) +
          f.x * f.z * key_line(i + X + Z, Y, c101, c111, w.y, f.y, k);
    g.z = w.x * w.y * key_line(i, Z, c000, c001, w.z, f.z, k) +
          f.x * w.y * key_line(i + X, Z, c100, c101, w.z, f.z, k) +
          w.x * f.y * key_line(i + Y, Z, c010, c011, w.z, f.z, k) +
          f.x * f.y * key_line(i + X + Y, Z, c110, c111, w.z, f.z, k);
    return g * (0.5 * V.dims.w);
}

// The normal of the surface of key k entered between the samples at t - dt and t of the ray
// o + u t: where the smoothed indicator crosses 1/2 by the linear estimate between the two
// samples, so that it does not depend on where the sample fell (render_reference.c does the
// same). Six bisections instead made the quick start's label frame 204 ms against 157
// (llvmpipe, with the 4^3 Sobel normal), for an image 67.8 dB from this.
vec3 crossing_normal(vec3 o, vec3 u, float t, float dt, uvec2 k)
{
    vec3 ps = o + u * t;
    float ib = indicator(ps, k), ia = indicator(o + u * (t - dt), k);
    if (ib >= 0.5 && ia < 0.5)
        ps = o + u * (t - dt + dt * (0.5 - ia) / (ib - ia));
    return key_normal(ps, k);
}

// Value (stored units) at level-0 voxel position p in the current leaf.
float sample_leaf(vec3 p)
{
    if (leaf_uniform)
        return leaf_value;
    vec3 c = clamp(p * (tc_scale / atlas_texels) + tc_off, tc_lo, tc_hi);
    return textureLod(atlas, c, 0.0).r * V.dims.w;
}

// The stored gradient (5x5x5 Sobel at level 0): the direction bytes scaled to the magnitude.
vec3 stored_gradient(vec3 p)
{
    vec3 c = clamp(p * (tc_scale / atlas_texels) + tc_off, tc_lo, tc_hi);
    vec4 q = textureLod(grad_atlas, c, 0.0);
    vec3 n = q.rgb * 2.0 - 1.0;
    float n2 = dot(n, n);
    return n2 > 0.0 ? n * (q.a * V.lcolor.w * inversesqrt(n2)) : vec3(0.0);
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
           (V.dims.w / (2.0 * h));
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

// Blinn-Phong, two-sided, with the headlight (L = H = V) or the world's light; no shading
// where the gradient vanishes.
vec3 shade(vec3 rgb, vec3 g)
{
    vec3 gw = mat3(V.g2w) * g;
    float g2 = dot(gw, gw), gmin = 1e-6 * V.dims.w;
#if TRACE
    if (shading == 0 || (shading == 1 && V.a.w == 0))
        return rgb;
    return trace_lit(rgb, g2 < gmin * gmin ? vec3(0.0) : gw * inversesqrt(g2), ray_view,
                     V.shade, samp_w, samp_hard);
#endif
    if (shading == 0 || (shading == 1 && V.a.w == 0) || g2 < gmin * gmin)
        return rgb;
    float inv = inversesqrt(g2);
    float d = abs(dot(gw, ray_L)) * inv;
    float dh = abs(dot(gw, ray_H)) * inv;
    return (rgb * (V.shade.x + V.shade.y * d) + vec3(V.shade.z * spec_pow(dh))) * V.lcolor.rgb;
}

// What a visible DVR or boundary sample of TF colour c adds: its colour, shaded, and its
// opacity, boundary enhanced (scaled before the step correction) in mode 3.
vec4 dvr_sample(vec4 c, vec3 p, float h, float dt, vec3 view)
{
    vec3 g = shading == 2 || (shading == 1 && V.a.w != 0) || mode == 3 ? gradient(p, h)
                                                                        : vec3(0.0);
    if (mode == 3) {
        vec3 gw = mat3(V.g2w) * g;
        float gl = length(gw);
        float gm = min(length(g) / (0.25 * V.dims.w), 1.0);
        float vd = gl > 1e-6 * V.dims.w ? 1.0 - abs(dot(gw / gl, view)) : 1.0;
        c.a = min(c.a * (bnd.x + bnd.y * pow(gm, bnd.z)) * pow(vd, view_dep), 1.0);
    }
    return vec4(shade(c.rgb, g), mode == 3 ? 1.0 - pow(1.0 - c.a, dt) : c.a);
}

// ---- functionally defined surfaces, and finding a leaf from the last one ----

float quad_at(int q, vec3 p)
{
    int b = csg_quad0 + 12 * q;
    return csg[b] * p.x * p.x + csg[b + 1] * p.y * p.y + csg[b + 2] * p.z * p.z +
           csg[b + 3] * p.x * p.y + csg[b + 4] * p.y * p.z + csg[b + 5] * p.x * p.z +
           csg[b + 6] * p.x + csg[b + 7] * p.y + csg[b + 8] * p.z + csg[b + 9];
}

// F' of surface s at world point p: its postfix program over the quadric table (inside
// where >= 0; vv_surface_eval() in render_world.c is the same).
float surf_eval(int s, vec3 p)
{
    float st[16];
    int sp = 0;
    int o0 = int(csg[20 * s + 16]), n = int(csg[20 * s + 17]);
    for (int i = o0; i < o0 + n; i++) {
        int op = int(csg[csg_op0 + 2 * i]), a = int(csg[csg_op0 + 2 * i + 1]);
        if (op == 0) {
            float f = quad_at(a, p);
            int pf = int(csg[csg_quad0 + 12 * a + 10]), pn = int(csg[csg_quad0 + 12 * a + 11]);
            for (int k = pf; k < pf + pn; k++) {
                float qv = quad_at(int(csg[csg_pert0 + 2 * k + 1]), p);
                if (qv >= 0.0)
                    f += csg[csg_pert0 + 2 * k] * qv * qv * qv;
            }
            st[sp++] = f;
        } else if (op == 3) {
            st[sp - 1] = -st[sp - 1];
        } else {
            float b = st[--sp];
            st[sp - 1] = op == 1 ? max(st[sp - 1], b) : min(st[sp - 1], b);
        }
    }
    return sp > 0 ? st[0] : -1.0;
}

// Blinn-Phong of a surface or mesh point, both sides lit, with the surfaces' light: unit
// normal n, k = (ka, kd, ks, shininess); vv__surface_lit() in render_mesh.c is the same.
vec3 surface_lit(vec3 rgb, vec3 n, vec3 view, vec4 k, vec3 x)
{
#if TRACE
    return trace_lit(rgb, n, view, k, x, true);
#endif
    vec3 L = surf_headlight != 0 ? view : surf_light;
    vec3 H = L + view;
    float hn = length(H);
    float dd = abs(dot(n, L)), dh = hn > 0.0 ? abs(dot(n, H) / hn) : 0.0;
    return (rgb * (k.x + k.y * dd) + vec3(k.z * pow(dh, k.w))) * surf_lcolor;
}

// The last surface or mesh hit's unit normal (zero: none) and reflectance.
vec3 hit_n;
float hit_r;

// A surface hit between t - dt and t: bisection to the crossing, shaded with the gradient
// of F' (central differences); returns the crossing's t and the colour with its opacity.
float surf_hit(int s, vec3 o, vec3 d, float t, float dt, vec3 view, out vec4 c)
{
    // Ten bisection steps, then the six central differences, through one call site of the
    // CSG program (each call site is a copy of it).
    float a = t - dt, b = t, h = 0.25 * surf_step;
    vec3 p = o + d * b, g = vec3(0.0);
    for (int k = 0; k < 16; k++) {
        vec3 q;
        if (k < 10) {
            q = o + d * (0.5 * (a + b));
        } else {
            if (k == 10)
                p = o + d * b;
            int ax = (k - 10) >> 1;
            q = p;
            q[ax] += (k & 1) == 0 ? h : -h;
        }
        float f = surf_eval(s, q);
        if (k < 10) {
            float m = 0.5 * (a + b);
            if (f >= 0.0)
                b = m;
            else
                a = m;
        } else {
            g[(k - 10) >> 1] += (k & 1) == 0 ? f : -f;
        }
    }
    vec3 rgb = vec3(csg[20 * s], csg[20 * s + 1], csg[20 * s + 2]);
    float gl = length(g);
    hit_n = gl > 0.0 ? -g / gl : vec3(0.0); // outward: F' falls outside
    hit_r = csg[20 * s + 19];
    if (gl > 0.0 || TRACE != 0)
        rgb = surface_lit(rgb, hit_n, view,
                          vec4(csg[20 * s + 4], csg[20 * s + 5], csg[20 * s + 6], csg[20 * s + 7]),
                          p);
    c = vec4(rgb, csg[20 * s + 3]);
    return b;
}

#if WMESH
// ---- meshes: per node 8 floats (lo, skip, hi, first * 8 + count or -1), per triangle 20
// (positions, normals, mesh), per mesh 16 (material, first cut, cuts, reflectance), cuts of
// 20 floats;
// vv__mesh_trace() and vv__mesh_shade() in render_mesh.c are the same.
layout(std430, binding = 8) readonly buffer Mesh { float mf[]; };
uniform int mesh_tri0, mesh_mat0, mesh_nodes;

vec3 mf3(int i)
{
    return vec3(mf[i], mf[i + 1], mf[i + 2]);
}

// The nearest hit with tmin < t <= tmax that no cut removes (ties: the higher priority),
// shaded into c; 1e30 when none.
float mesh_next(vec3 o, vec3 d, float tmin, float tmax, vec3 view, out vec4 c)
{
    c = vec4(0.0);
    vec3 inv = 1.0 / d;
    for (int pass = 0; pass < 8; pass++) {
        float best = tmax, bu = 0.0, bv = 0.0;
        int found = -1, prio = 0;
        for (int i = 0; i < mesh_nodes;) {
            int b = 8 * i;
            vec3 ta = (mf3(b) - o) * inv, tb = (mf3(b + 4) - o) * inv;
            vec3 lo = min(ta, tb), hi = max(ta, tb);
            float t0 = max(tmin, max(lo.x, max(lo.y, lo.z)));
            float t1 = min(best, min(hi.x, min(hi.y, hi.z)));
            if (t0 > t1) {
                i = floatBitsToInt(mf[b + 3]);
                continue;
            }
            int fc = floatBitsToInt(mf[b + 7]);
            for (int k = 0; fc >= 0 && k < (fc & 7); k++) {
                int tr = mesh_tri0 + 20 * ((fc >> 3) + k);
                vec3 p0 = mf3(tr), e1 = mf3(tr + 3) - p0, e2 = mf3(tr + 6) - p0;
                vec3 pv = cross(d, e2);
                float det = dot(e1, pv);
                if (abs(det) < 1e-20)
                    continue;
                float id = 1.0 / det;
                vec3 tv = o - p0;
                float u = dot(tv, pv) * id;
                if (u < 0.0 || u > 1.0)
                    continue;
                vec3 qv = cross(tv, e1);
                float v = dot(d, qv) * id;
                if (v < 0.0 || u + v > 1.0)
                    continue;
                float t = dot(e2, qv) * id;
                if (!(t > tmin && t <= best))
                    continue;
                int m = floatBitsToInt(mf[tr + 18]);
                int pr = int(mf[mesh_mat0 + 16 * m + 8]);
                if (found >= 0 && t == best && pr <= prio)
                    continue;
                best = t;
                found = tr;
                prio = pr;
                bu = u;
                bv = v;
            }
            i++;
        }
        if (found < 0)
            return 1e30;
        int m = floatBitsToInt(mf[found + 18]), mb = mesh_mat0 + 16 * m;
        vec3 p = o + d * best;
        bool away = false;
        int c0 = int(mf[mb + 9]), nc = int(mf[mb + 10]);
        for (int k = 0; k < nc && !away; k++) {
            int q = c0 + 20 * k;
            vec3 pc = vec3(dot(vec4(mf[q], mf[q + 1], mf[q + 2], mf[q + 3]), vec4(p, 1.0)),
                           dot(vec4(mf[q + 4], mf[q + 5], mf[q + 6], mf[q + 7]), vec4(p, 1.0)),
                           dot(vec4(mf[q + 8], mf[q + 9], mf[q + 10], mf[q + 11]), vec4(p, 1.0)));
            away = cut_removes(pc, ivec2(int(mf[q + 12]), int(mf[q + 13])), mf3(q + 14),
                               mf3(q + 17));
        }
        if (away) {
            tmin = best;
            continue;
        }
        vec3 n = (1.0 - bu - bv) * mf3(found + 9) + bu * mf3(found + 12) + bv * mf3(found + 15);
        vec3 rgb = mf3(mb);
        float nl = length(n);
        hit_n = nl > 0.0 ? n / nl : vec3(0.0);
        hit_r = mf[mb + 11];
#if !SHADOW_PASS
        if (nl > 0.0 || TRACE != 0)
            rgb = surface_lit(rgb, hit_n, view,
                              vec4(mf[mb + 4], mf[mb + 5], mf[mb + 6], mf[mb + 7]), p);
#endif
        c = vec4(rgb, mf[mb + 3]);
        return best;
    }
    return 1e30;
}
#endif

// The leaf holding p, from the leaf n the volume was in (-1: none yet): ropes across the
// faces p lies beyond, then down to a leaf.
// (One descent at the end: on llvmpipe each inlined descent costs a pass whether taken or not.)
int locate(int n, int root, vec3 p)
{
    int from = root;
    for (int g = 0; g < 64 && n >= 0; g++) {
        vec4 b = node_box(n);
        bvec3 lo = lessThan(p, b.xyz), hi = greaterThanEqual(p, b.xyz + b.w);
        if (!any(lo) && !any(hi)) {
            from = n;
            break;
        }
        int f = lo.x ? 0 : hi.x ? 1 : lo.y ? 2 : hi.y ? 3 : lo.z ? 4 : 5;
        n = node_rope(n, f);
    }
    return descend(from, p);
}

// ---- the ray ----------------------------------------------------------------------------

vec4 acc;
bool hit;           // iso: a surface was hit
uvec2 first_id;     // outline: 2 + label table offset and id of the first visible label; x 1: none
uint nsamples;
float best_mip;     // MIP: the largest value over type_max, its volume and value
int best_vol;
float best_val;

// The volumes the ray crosses, by entry: world index, entry and exit (world distance), the
// ray in the volume's level-0 voxel coordinates (p = vo + vl t), |vl|, the label key of the
// last sample (KEY_NONE: none) and the leaf of the last overlap sample (-1: none).
int na;
int act[MAXA];
float ta[MAXA], tb[MAXA], vlen[MAXA];
vec3 vo_[MAXA], vl_[MAXA];
uvec2 pk[MAXA];
int cur[MAXA];
float sa[MAXS], sb[MAXS], sprev[MAXS]; // surfaces: where the ray is within their bounds

bool ray_done()
{
    return (hit || acc.a >= ert) && (labels != 3 || first_id.x != 1u);
}

#if TRACE
// Reflections: this ray's weight in the pixel, whether it may leave a reflected ray, and the
// one it left (origin, direction, weight).
float cur_w;
bool may_bounce, pend;
vec3 pend_o, pend_d;
float pend_w;

// A surface or mesh hit composited: a reflective one gives (1 - reflectance) of its colour
// and, the first on a ray that may still bounce, leaves its reflected ray (over_hit() in
// render_reference.c).
void over_hit(vec4 c, vec3 n, float r, vec3 x)
{
    if (r > 0.0) {
        if (may_bounce && !pend) {
            float dn = dot(ray_d, n);
            pend_d = ray_d - 2.0 * dn * n;
            pend_o = x + (dn < 0.0 ? 1.0 : -1.0) * n * tr_eps;
            pend_w = cur_w * (1.0 - acc.a) * c.a * r;
            pend = true;
        }
        c.rgb *= 1.0 - r;
    }
    acc = over(acc, c);
}
#define OVER_MESH() over_hit(mc, mc_nr.xyz, mc_nr.w, ray_o + ray_d * mt)
#else
#define OVER_MESH() acc = over(acc, mc)
#endif

// The exit distance of leaf nd along p = vo + vu t (level-0 voxels), not before tcur, and
// the face it leaves by (0 -x, 1 +x, ... 5 +z; -1 where the ray never leaves it), the first
// axis (x, y, z) of the nearest exit winning ties. dsel: 1 where vu >= 0; vinv: 1 / vu, huge
// where vu is 0 (by multiplication: that axis never wins).
float leaf_exit(Node nd, vec3 vo, vec3 vu, vec3 dsel, vec3 vinv, float tcur, out int face)
{
    vec3 tv = (nd.box.xyz + dsel * nd.box.w - vo) * vinv;
    float tx = min(tv.x, min(tv.y, tv.z));
    int fa = tv.x <= tv.y && tv.x <= tv.z ? 0 : tv.y <= tv.z ? 1 : 2;
    face = tx < 1e29 ? 2 * fa + int(vu[fa] > 0.0) : -1;
    return max(tx, tcur);
}

// The rope of a fetched node across face f (-1: none, or no face).
int rope_at(Node nd, int f)
{
    return f < 0 ? -1 : f < 4 ? nd.r0[f] : nd.r1[f - 4];
}

// A segment [tcur_w, t1_w) of the ray where volume act[i] alone is, its samples from t_w on:
// the stackless traversal of its rope octree, leaf by leaf.
void march(int i, int vol, float tcur_w, inout float t_w, float t1_w)
{
    vol_use(vol, ray_view);
    vec3 view = ray_view;
    vec3 vo = vo_[i];
    float len = vlen[i];
    vec3 vu = vl_[i] / len;
    // Level-0 voxel space: t counts voxels along the ray.
    float t = t_w * len, t1 = t1_w * len, tcur = tcur_w * len;
    float dt = step_vox;
    uvec2 prev_key = pk[i];
    float vmax = 0.0;
    bool outl = lab_on && labels == 3;
    int n = descend(V.a.x, vo + vu * (tcur + EPS));
    // Exit distances by multiplication: the far face of each axis and 1 / direction (a huge
    // number where the ray is parallel to the axis, so that axis never wins).
    vec3 dsel = vec3(greaterThanEqual(vu, vec3(0.0)));
    vec3 vinv = vec3(vu.x != 0.0 ? 1.0 / vu.x : 1e30, vu.y != 0.0 ? 1.0 / vu.y : 1e30,
                     vu.z != 0.0 ? 1.0 / vu.z : 1e30);
    int row = 1; // TF row of the current sampling step (level 0)
    for (int guard = 0; guard < 65536; guard++) {
        Node nd = node_at(n);
        // Empty leaves followed by another leaf are crossed in a loop of their own: on
        // llvmpipe every pass of the loop below costs its whole body, sampling and shading
        // included, whichever lanes need it.
        for (int e = 0; e < 65536 && nd.a.y == SLOT_EMPTY && brute == 0; e++) {
            int face;
            float tx = leaf_exit(nd, vo, vu, dsel, vinv, tcur, face);
            int M = rope_at(nd, face);
            if (tx >= t1 || M < 0)
                break; // (the leaf is drawn below, as the last)
            if (nd.a.z >= 0 && acc.a < ert)
                feedback[nd.a.z] = frame;
            if (t < tx)
                t += ceil((tx - t) / dt) * dt;
            prev_key = KEY_NONE;
            tcur = tx;
            n = descend(M, vo + vu * (tcur + EPS));
            nd = node_at(n);
        }
        int face;
        float tx = leaf_exit(nd, vo, vu, dsel, vinv, tcur, face);
        float te = min(tx, t1);
        if (nd.a.z >= 0 && acc.a < ert)
            feedback[nd.a.z] = frame;
        leaf_setup(nd);
        if (nd.a.y == SLOT_EMPTY && brute == 0) {
            if (t < te)
                t += ceil((te - t) / dt) * dt;
            prev_key = KEY_NONE; // nothing visible in between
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
            // A do-while under an if: on llvmpipe a loop that tests at its top costs one more
            // pass of its body (here the sampling and shading), the one where every ray leaves.
            if (t < te) do {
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
                    if (lab_on && (labels == 1 || labels == 5))
                        prev_key = KEY_NONE;
                }
                if (t >= te)
                    break;
                vec3 p = vo + vu * t;
                nsamples++;
                if (CUTS != 0 && cut_away(p)) {
                    prev_key = KEY_NONE; // a cut face: what follows is entered anew
                    t += dt;
                    continue;
                }
                if (lab_on && (labels == 1 || labels == 5)) {
                    // Label surfaces: a sample whose key differs from the previous one's
                    // enters a new surface; a visible one is composited at its opacity. The
                    // samples that enter none take the key alone, in a loop of their own, so
                    // that on llvmpipe the lanes pay for the normal together (a cut sample
                    // reads as KEY_NONE: what follows it is entered anew).
                    uvec2 k = key_of(label_pair(p));
                    while (!enters(k, prev_key) && t + dt < te) {
                        prev_key = k;
                        t += dt;
                        p = vo + vu * t;
                        nsamples++;
                        k = CUTS != 0 && cut_away(p) ? KEY_NONE : key_of(label_pair(p));
                    }
                    bool entered = enters(k, prev_key);
                    prev_key = k;
                    if (entered) {
                        vec4 c = key_color(k);
                        vec3 g = vec3(0.0);
                        if (shading == 2 || (shading == 1 && V.a.w != 0))
                            g = crossing_normal(vo, vu, t, dt, k);
                        AT(t / len, true)
                        acc = over(acc, vec4(shade(c.rgb, g), c.a));
                        if (acc.a >= ert)
                            break;
                    }
                    t += dt;
                    continue;
                }
                if (outl) {
                    if (first_id.x == 1u) {
                        uint id = label_at(p);
                        if (label_rgba(id).a > 0.0)
                            first_id = uvec2(uint(V.b.w) + 2u, id);
                    }
                    // The scan is done; the ray goes on for the first visible label only.
                    if (hit || acc.a >= ert) {
                        if (first_id.x != 1u)
                            break;
                        t += dt;
                        continue;
                    }
                }
                if (!lab_on && (mode == 0 || mode == 3) && (shading != 0 || mode == 3)) {
                    // Transparent samples take the value and the TF alone, in a loop of their
                    // own, so that on llvmpipe only samples that show pay for the gradient and
                    // the shading. The same samples as below, cut ones counted transparent.
                    // (A do-while: its first pass is the sample at p, so that a visible one
                    // does not also pay a masked pass of the loop on llvmpipe.)
                    vec4 c;
                    int k = 0;
                    do {
                        if (k > 0) {
                            t += dt;
                            p = vo + vu * t;
                            nsamples++;
                        }
                        c = tf_row(sample_leaf(p), mode == 3 ? 0 : row);
                        if (k > 0 && CUTS != 0 && cut_away(p))
                            c.a = 0.0;
                        k++;
                    } while (c.a <= 0.0 && t + dt < te);
                    if (c.a > 0.0) {
                        AT(t / len, false)
                        acc = over(acc, dvr_sample(c, p, h, dt, view));
                        if (acc.a >= ert)
                            break;
                    }
                    t += dt;
                    continue;
                }
                bool keep = true;
                vec4 lc = vec4(0.0);
                if (lab_on && (labels == 2 || labels == 4)) {
                    lc = label_rgba(label_at(p));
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
                        if (lab_on && labels == 2 && lc.a > 0.0)
                            c.rgb = mix(c.rgb, lc.rgb, tint * lc.a);
                        AT(hi / len, true)
                        acc = vec4(shade(c.rgb, gradient(ph, h)), 1.0);
                        hit = true;
                        if (!outl || first_id.x != 1u)
                            break;
                    }
                } else {
                    vec4 c = tf_row(v, mode == 3 ? 0 : row);
                    if (lab_on && labels == 2 && lc.a > 0.0)
                        c.rgb = mix(c.rgb, lc.rgb, tint * lc.a);
                    if (!keep)
                        c.a = 0.0;
                    if (c.a > 0.0) {
                        AT(t / len, false)
                        acc = over(acc, dvr_sample(c, p, h, dt, view));
                        if (acc.a >= ert && (!outl || first_id.x != 1u))
                            break;
                    }
                }
                t += dt;
            } while (t < te);
        }
        bool done = (hit || acc.a >= ert) && (!outl || first_id.x != 1u);
        if (done || tx >= t1 || face < 0)
            break;
        int M = rope_at(nd, face);
        if (M < 0)
            break;
        tcur = tx;
        n = descend(M, vo + vu * (tcur + EPS));
    }
    pk[i] = prev_key;
    t_w = t / len;
    if (mode == 1 && vmax / V.dims.w > best_mip) {
        best_mip = vmax / V.dims.w;
        best_vol = act[i];
        best_val = vmax;
    }
}

// march() of the ray's volume i.
void march_one(int i, float tcur_w, inout float t_w, float t1_w)
{
#if NVOL1
    march(i, one_vol, tcur_w, t_w, t1_w);
#else
    march(i, act[i], tcur_w, t_w, t1_w);
#endif
}

// The exit distance (along p = vo + vl t) of the box [lo, lo + e].
float box_exit(vec3 vo, vec3 vl, vec3 lo, float e)
{
    float tx = 1e30;
    for (int k = 0; k < 3; k++) {
        if (vl[k] > 0.0)
            tx = min(tx, (lo[k] + e - vo[k]) / vl[k]);
        else if (vl[k] < 0.0)
            tx = min(tx, (lo[k] - vo[k]) / vl[k]);
    }
    return tx;
}

// The first sample after t on the grid t + k dt (world distances along the ray p = vo + vl t)
// that may show, within the current leaf and before te: the volume's TF makes the samples
// before it transparent (or they are cut away), so the volume sleeps until then and the
// others are cast without it. The leaf's sampling state and the volume's record are set.
float clear_until(vec3 vo, vec3 vl, Node nd, float t, float dt, float te)
{
    float end = min(te, box_exit(vo, vl, nd.box.xyz, nd.box.w));
    float t2 = t + dt;
    while (t2 < end) {
        vec3 p = vo + vl * t2;
        if (tf_row(sample_leaf(p), 0).a > 0.0 && !(CUTS != 0 && cut_away(p)))
            break; // (taken again when the volume wakes)
        nsamples++;
        t2 += dt;
    }
    return t2;
}

float wake[MAXA]; // overlap(): the volume is empty before this distance

// The 4x4x4 cell of leaf nd's brick (edge cell) that holds p, clamped to the brick, and
// whether the volume's TF makes the cell that holds p empty.
ivec3 cell_of(Node nd, vec3 p, float cell)
{
    return clamp(ivec3(floor((p - nd.data.xyz) / cell)), ivec3(0), ivec3(3));
}

bool empty_cell(Node nd, vec3 p)
{
    if (nd.a.y < 0 || cell_edge <= 0)
        return false;
    ivec3 ci = cell_of(nd, p, float(cell_edge) * nd.data.w);
    int bit = ci.x + 4 * ci.y + 16 * ci.z;
    uint bits = uint(bit < 32 ? nd.r1.z : nd.r1.w);
    return ((bits >> uint(bit & 31)) & 1u) == 0u;
}

// The exit distance, along p = vo + vl t, of the cell of leaf nd's brick that holds p.
float cell_exit(Node nd, vec3 vo, vec3 vl, vec3 p)
{
    float cell = float(cell_edge) * nd.data.w;
    return box_exit(vo, vl, nd.data.xyz + vec3(cell_of(nd, p, cell)) * cell, cell);
}

// Volume i, in an empty leaf or an empty cell at t (its leaf cur[i]): where the run of empty
// cells that holds t ends within the leaf (an empty leaf: its exit), not past te (at most 16
// cells). The run stops at the leaf's exit: the next leaf is marked wanted by the sample that
// finds it, so only if the ray gets there (occlusion culling), and finding it here would
// cost every overlap step a masked pass of the ropes' walk on llvmpipe.
float sleep_until(int i, float t, float te)
{
    vec3 vo = vo_[i], vl = vl_[i];
    float eps = EPS / vlen[i];
    Node nd = node_at(cur[i]);
    float tx = min(box_exit(vo, vl, nd.box.xyz, nd.box.w), te), tw = t;
    if (nd.a.y == SLOT_EMPTY)
        return tx;
    for (int g = 0; g < 16 && tw < tx; g++) {
        vec3 p = vo + vl * (tw + eps);
        if (!empty_cell(nd, p))
            break;
        tw = max(tw, cell_exit(nd, vo, vl, p));
    }
    return min(tw, tx);
}

#if TRIM
// Whether a run of empty space may cross leaf nd without a sample marking it wanted: it holds
// nothing, or it is drawn with its own brick (resident; the cells say where it is empty).
// Holes, leaves drawn coarser and uniform leaves are sampled, so that a ray that gets there
// marks their bricks (occlusion culling: bricks behind what the ray meets stay unloaded).
bool crossable(Node nd)
{
    if (nd.a.y == SLOT_EMPTY)
        return nd.a.z < 0;
    return nd.a.y >= 0 && cell_edge > 0 &&
           nd.box.w == float(slot_edge - 2 * brick_apron) * nd.data.w;
}

// From t in leaf n along p = vo + vl t (a volume's level-0 voxels; root: its octree): where
// the run of empty leaves and cells (under its TF) that holds t ends, not past te (at most 32
// of them). The run crosses the leaf it starts in and the crossable() leaves after it.
float empty_run(int n, int root, vec3 vo, vec3 vl, float t, float te)
{
    float eps = EPS / length(vl);
    Node nd = node_at(n);
    float tw = t;
    for (int g = 0; g < 32 && tw < te; g++) {
        vec3 p = vo + vl * (tw + eps);
        float tx = box_exit(vo, vl, nd.box.xyz, nd.box.w);
        if (nd.a.y != SLOT_EMPTY) {
            if (!empty_cell(nd, p))
                break;
            tx = min(tx, cell_exit(nd, vo, vl, p));
        }
        tw = max(tw, tx);
        p = vo + vl * (tw + eps);
        if (tw >= te ||
            all(greaterThanEqual(p, nd.box.xyz)) && all(lessThan(p, nd.box.xyz + nd.box.w)))
            continue;
        int m = locate(n, root, p);
        Node nm = node_at(m);
        if (!crossable(nm))
            break;
        n = m;
        nd = nm;
    }
    return min(tw, te);
}

// The part [t0, t1) of the ray p = vo + vl t through volume v's box that may show: the empty
// runs at either end are dropped (t0 >= t1: nothing along the ray), from crossable() leaves
// only. It is found before the ray gets there: the leaves it crosses are not marked.
void trim(int v, vec3 vo, vec3 vl, inout float t0, inout float t1)
{
    int root = vols[v].a.x;
    float eps = EPS / length(vl);
    int n = descend(root, vo + vl * (t0 + eps));
    if (crossable(node_at(n)))
        t0 = empty_run(n, root, vo, vl, t0, t1);
    if (t0 >= t1)
        return;
    vec3 ve = vo + vl * t1;
    n = descend(root, ve - vl * eps);
    if (crossable(node_at(n)))
        t1 -= empty_run(n, root, ve, -vl, 0.0, t1 - t0);
}
#endif

// An overlap sample's visible sample c of a volume of priority prio: the highest priority
// seen so far at this sample wins, equal ones blend (the colour weighted by opacity, the
// transparencies multiplied).
void blend(vec4 c, int prio, inout int top, inout vec3 csum, inout float asum, inout float keep)
{
    if (prio < top)
        return;
    if (prio > top) {
        top = prio;
        csum = vec3(0.0);
        asum = 0.0;
        keep = 1.0;
    }
    csum += c.a * c.rgb;
    asum += c.a;
    keep *= 1.0 - c.a;
}

// The ray's volume i and the leaf it was last in, made current (its record and the leaf's
// sampling state), for the passes of an overlap step after the volumes' loop.
Node volume_leaf(int i, vec3 view)
{
    vol_use(act[i], view);
    Node nd = node_at(cur[i]);
    leaf_setup(nd);
    return nd;
}

// A segment [s, te) where several volumes or a surface are, its samples from t on: one grid as
// fine as the finest volume there; at each sample every volume finds its leaf, visible
// samples of the highest priority blend, surfaces entered since the last sample go in nearest
// first. A volume in an empty leaf or cell sleeps until the ray leaves it (wake[], kept over
// the segment); once one volume alone is awake (and no surface is near), it returns that
// volume in alone and where another wakes in until, for the caller to cast it alone (march())
// and come back; while none is, the ray leaps to the first that does.
void overlap(float s, inout float t, float te, out int alone, out float until)
{
    alone = -1;
    until = te;
    float dt = 1e30;
    for (int i = 0; i < na; i++)
        if (ta[i] <= s && s < tb[i])
            dt = min(dt, step_vox / vlen[i]);
    if (dt > 1e29)
        dt = surf_step;
    vec3 view = ray_view;
    for (int guard = 0; guard < 1000000 && t < te && !ray_done(); guard++) {
        bool surf_here = false;
#if WSURF
        for (int k = 0; k < nsurf; k++)
            surf_here = surf_here || (sa[k] <= t && t < sb[k]);
#endif
        int nawake = 0, one = 0;
        int aw[MAXA]; // the awake volumes: only they take the sample's full code
        float tw = te;
        for (int i = 0; i < na; i++) {
            if (t < ta[i] || t >= tb[i])
                continue;
            if (wake[i] > t) {
                tw = min(tw, wake[i]);
                continue;
            }
            aw[nawake++] = i;
            one = i;
        }
        if (!surf_here && nawake == 0) {
            t += max(ceil((tw - t) / dt), 1.0) * dt;
            continue;
        }
        if (!surf_here && nawake == 1 && (WSURF == 0 || vols[act[one]].b.z == 0)) {
            // Cast alone by the caller, which comes back here after (march() is not inlined
            // in this loop: on llvmpipe it would cost every step a masked pass).
            alone = one;
            until = tw;
            break;
        }
#if WSURF
        float ht[MAXS];
        vec4 hc[MAXS];
#if TRACE
        vec4 hnr[MAXS]; // normal, reflectance
#endif
        int nh = 0;
        float skip = 1e30; // grid steps no surface can cross from here (vv__surf_skip)
        for (int k = 0; k < nsurf; k++) {
            if (t < sa[k] || t >= sb[k])
                continue;
            float f = surf_eval(k, ray_o + ray_d * t);
            // A ray clipped to a region (sort-last on several ranks) may start inside the
            // surface's bounds: the grid sample before its first lies in the region before,
            // whose rank does not draw a crossing after its last sample; its sign is taken
            // here, so that such a crossing is drawn once, by this rank.
            if (clip_on != 0 && sprev[k] == 0.0 && t - dt >= sa[k])
                sprev[k] = surf_eval(k, ray_o + ray_d * (t - dt));
            float L = csg[20 * k + 14];
            skip = min(skip, L > 0.0 ? floor(0.9 * abs(f) / (L * dt)) : 0.0);
            if (sprev[k] < 0.0 && f >= 0.0 && t - dt >= sa[k]) {
                vec4 c;
                float th = surf_hit(k, ray_o, ray_d, t, dt, view, c);
                int j = nh++;
                while (j > 0 && ht[j - 1] > th) {
                    ht[j] = ht[j - 1];
                    hc[j] = hc[j - 1];
#if TRACE
                    hnr[j] = hnr[j - 1];
#endif
                    j--;
                }
                ht[j] = th;
                hc[j] = c;
#if TRACE
                hnr[j] = vec4(hit_n, hit_r);
#endif
            }
            sprev[k] = f;
        }
        for (int j = 0; j < nh; j++)
#if TRACE
            over_hit(hc[j], hnr[j].xyz, hnr[j].w, ray_o + ray_d * ht[j]);
#else
            acc = over(acc, hc[j]);
#endif
#endif
        int top = -2147483647;
        vec3 csum = vec3(0.0);
        float asum = 0.0, keep = 1.0;
        // Visible DVR samples are shaded after this loop, in one of their own (a shading here
        // would cost every volume's pass on llvmpipe, visible or not).
        int nv = 0, nl = 0, nsl = 0;
        int vis_i[MAXA], la_i[MAXA]; // (and the transparent ones look ahead in one after)
        int sl_i[MAXA];              // (the empty ones too)
        vec4 vis_c[MAXA];
        for (int j = 0; j < nawake; j++) {
            int i = aw[j];
            // The volume's record is read only for a sample it takes.
            vec3 vo = vo_[i], vl = vl_[i];
            vec3 p = vo + vl * t;
            int n = locate(cur[i], vols[act[i]].a.x, p);
            Node nd = node_at(n);
            if (n != cur[i] && nd.a.z >= 0 && acc.a < ert)
                feedback[nd.a.z] = frame; // once per leaf entered
            cur[i] = n;
            leaf_setup(nd);
            // An empty leaf, or an empty 4x4x4 cell of the brick under this volume's TF: the
            // volume sleeps to the end of the run of them, found in a loop after this one.
            if (brute == 0 && (nd.a.y == SLOT_EMPTY || empty_cell(nd, p))) {
                sl_i[nsl++] = i;
                pk[i] = KEY_NONE;
                continue;
            }
            nsamples++;
            vol_use(act[i], view);
            if (CUTS != 0 && cut_away(p)) {
                pk[i] = KEY_NONE;
                continue;
            }
#if WSURF
            if (V.b.z > 0 && surf_eval(V.b.z - 1, ray_o + ray_d * t) < 0.0)
                continue; // outside the surface that bounds this volume
#endif
            float dtv = dt * vlen[i]; // the step in this volume's level-0 voxels
            float h = 0.5 * (nd.a.y < 0 ? 1.0 : nd.data.w);
            vec4 c;
            if (lab_on && (labels == 1 || labels == 5)) {
                uvec2 k = key_of(label_pair(p));
                bool entered = enters(k, pk[i]);
                pk[i] = k;
                if (!entered)
                    continue;
                c = key_color(k);
                vec3 g = vec3(0.0);
                if (shading == 2 || (shading == 1 && V.a.w != 0))
                    g = crossing_normal(vo, vl, t, dt, k);
                AT(t, true)
                c = vec4(shade(c.rgb, g), c.a);
            } else {
                if (lab_on && labels == 3) {
                    if (first_id.x == 1u) {
                        uint id = label_at(p);
                        if (label_rgba(id).a > 0.0)
                            first_id = uvec2(uint(V.b.w) + 2u, id);
                    }
                    if (hit || acc.a >= ert)
                        continue;
                }
                bool kp = true;
                vec4 lc = vec4(0.0);
                if (lab_on && (labels == 2 || labels == 4)) {
                    lc = label_rgba(label_at(p));
                    kp = labels == 2 || lc.a > 0.0;
                }
                float v = sample_leaf(p);
                if (mode == 1) {
                    if (kp && v / V.dims.w > best_mip) {
                        best_mip = v / V.dims.w;
                        best_vol = act[i];
                        best_val = v;
                    }
                    continue;
                }
                if (mode == 2) {
                    if (v < iso || !kp)
                        continue;
                    float lo = t - dt, hi = t;
                    for (int k = 0; k < 8; k++) {
                        float mid = 0.5 * (lo + hi);
                        if (sample_leaf(vo + vl * mid) >= iso)
                            hi = mid;
                        else
                            lo = mid;
                    }
                    vec3 ph = vo + vl * hi;
                    c = tf_lookup(iso);
                    if (lab_on && labels == 2 && lc.a > 0.0)
                        c.rgb = mix(c.rgb, lc.rgb, tint * lc.a);
                    AT(hi, true)
                    c = vec4(shade(c.rgb, gradient(ph, h)), 1.0);
                    hit = true;
                } else {
                    // Opacity per voxel of travel in this volume (mode 3 corrects after the
                    // enhancement, in dvr_sample()): the TF's step row where the grid is
                    // this volume's own step (as where one volume is alone).
                    bool own = mode == 0 && abs(dtv - step_vox) <= 1e-5 * step_vox;
                    c = tf_row(v, own ? 1 : 0);
                    if (lab_on && labels == 2 && lc.a > 0.0)
                        c.rgb = mix(c.rgb, lc.rgb, tint * lc.a);
                    if (!kp || c.a <= 0.0) {
                        // Transparent here: asleep up to its next sample that may show, so
                        // that a volume alone awake is cast by march() meanwhile (half a step
                        // before it: that sample is then taken here, whatever the rounding of
                        // march()'s distances).
                        if (!lab_on && nd.a.y >= 0 && brute == 0)
                            la_i[nl++] = i;
                        continue;
                    }
                    if (mode == 0 && !own)
                        c.a = 1.0 - pow(1.0 - c.a, dtv);
                    vis_i[nv] = i;
                    vis_c[nv++] = c;
                    continue;
                }
            }
            blend(c, V.a.z, top, csum, asum, keep);
        }
        for (int j = 0; j < nsl; j++) {
            int i = sl_i[j];
            wake[i] = sleep_until(i, t, te);
        }
        for (int j = 0; j < nl; j++) {
            int i = la_i[j];
            Node nd = volume_leaf(i, view);
            wake[i] = clear_until(vo_[i], vl_[i], nd, t, dt, te) - 0.5 * dt;
        }
        for (int j = 0; j < nv; j++) {
            int i = vis_i[j];
            Node nd = volume_leaf(i, view);
            float h = 0.5 * (nd.a.y < 0 ? 1.0 : nd.data.w);
            AT(t, false)
            blend(dvr_sample(vis_c[j], vo_[i] + vl_[i] * t, h, dt * vlen[i], view), V.a.z, top,
                  csum, asum, keep);
        }
        if (asum > 0.0)
            acc = over(acc, vec4(csum / asum, 1.0 - keep));
        float n = 1.0;
#if WSURF
        // No volume's box holds t: surface-only samples that no surface can cross between are
        // skipped, up to the segment's end (the grid stays the same).
        bool inside = false;
        for (int i = 0; i < na; i++)
            inside = inside || (ta[i] <= t && t < tb[i]);
        if (!inside && skip < 1e29)
            n = max(1.0, min(skip, floor((te - t) / dt)));
#endif
        t += n * dt;
    }
}

#if !NVOL1
// The ray's tile list (sorted by the volumes' near distances, Vol.c.y as float bits): a
// volume is intersected only once the ray has come that far (pull()), and dropped once the
// ray has left it (compact()).
int tl_first, tl_count, tl_next;
bool bounce_ray; // a reflected ray: every volume from its start

float near_of(int k)
{
    return bounce_ray ? -1e30 : intBitsToFloat(vols[int(tiles[tl_first + k])].c.y);
}

void pull(float s)
{
    while (tl_next < tl_count && near_of(tl_next) <= s) {
        int v = int(tiles[tl_first + tl_next]);
        tl_next++;
        vec3 a = (vols[v].w2v * vec4(ray_o, 1.0)).xyz, u = mat3(vols[v].w2v) * ray_d;
        float t0, t1;
        if (!ray_box(a, u, vec3(0.0), vols[v].dims.xyz, t0, t1) || t1 <= max(t0, s))
            continue;
        t0 = max(t0, 0.0);
#if TRIM
        if (brute == 0) {
            trim(v, a, u, t0, t1);
            if (t1 <= max(t0, s))
                continue;
        }
#endif
        // Sorted by entry; past MAXA the farthest entry goes.
        int j = na;
        if (na == MAXA) {
            if (t0 >= ta[MAXA - 1])
                continue;
            j = MAXA - 1;
        } else {
            na++;
        }
        while (j > 0 && ta[j - 1] > t0) {
            act[j] = act[j - 1];
            ta[j] = ta[j - 1];
            tb[j] = tb[j - 1];
            vo_[j] = vo_[j - 1];
            vl_[j] = vl_[j - 1];
            vlen[j] = vlen[j - 1];
            pk[j] = pk[j - 1];
            cur[j] = cur[j - 1];
            j--;
        }
        act[j] = v;
        ta[j] = t0;
        tb[j] = t1;
        vo_[j] = a;
        vl_[j] = u;
        vlen[j] = length(u); // voxels per world unit along the ray
        pk[j] = KEY_NONE;
        cur[j] = -1;
    }
}

void compact(float s)
{
    int j = 0;
    for (int i = 0; i < na; i++) {
        if (tb[i] <= s)
            continue;
        if (j != i) {
            act[j] = act[i];
            ta[j] = ta[i];
            tb[j] = tb[i];
            vo_[j] = vo_[i];
            vl_[j] = vl_[i];
            vlen[j] = vlen[i];
            pk[j] = pk[i];
            cur[j] = cur[i];
        }
        j++;
    }
    na = j;
}

// The ray from distance pn to pf through the world: the pixel px's tile list, or (a
// reflected ray) every volume.
void world_ray(ivec2 px, float pn, float pf, float jit)
{
    // Several volumes: the tile's list, surfaces from their bounds; samples on a grid from the
    // eye (dtj: the step of the finest voxel), which each segment takes up where it starts.
#if TRACE
    if (bounce_ray) {
        tl_first = all_first;
        tl_count = nvol;
    } else
#endif
    {
        int tile = (px.x >> 4) + (px.y >> 4) * tiles_x;
        tl_first = int(tiles[tile]);
        tl_count = int(tiles[tile + 1]) - tl_first;
    }
    tl_next = 0;
    float dtj = surf_step;
#if WSURF
    for (int k = 0; k < nsurf; k++) {
        sa[k] = 1e30;
        sb[k] = -1e30;
        sprev[k] = 0.0;
        if (csg[20 * k + 18] != 0.0)
            continue;
        vec3 lo = vec3(csg[20 * k + 8], csg[20 * k + 9], csg[20 * k + 10]);
        vec3 hi = vec3(csg[20 * k + 11], csg[20 * k + 12], csg[20 * k + 13]);
        float t0, t1;
        if (!ray_box(ray_o, ray_d, lo, hi, t0, t1) || t1 <= max(t0, 0.0))
            continue;
        sa[k] = max(t0, 0.0);
        sb[k] = t1;
    }
    int ns = nsurf;
#else
    int ns = 0;
#endif
    float s = pn, t = -1e30;
#if WMESH
    vec4 mc, mc_nr;
    float mt = mesh_next(ray_o, ray_d, pn, pf, ray_view, mc);
    mc_nr = vec4(hit_n, hit_r);
#endif
    pull(s);
    for (int seg = 0; seg < 4096 && s < pf && !ray_done(); seg++) {
        float te;
        int nact, one;
        bool surf, ahead;
        // The segment from s; a gap before the next volume or surface is crossed in the same
        // pass (on llvmpipe each pass of this loop costs its whole body, the casts included,
        // whichever rays need it).
        for (int gap = 0; gap < 2; gap++) {
            compact(s);
            te = pf;
            nact = 0;
            one = 0;
            for (int i = 0; i < na; i++) {
                if (ta[i] > s) {
                    te = min(te, ta[i]);
                } else {
                    nact++;
                    one = i;
                    te = min(te, tb[i]);
                }
            }
            // The volumes the ray could enter before te: pulled now, so that their near
            // distances are no segment boundaries.
            while (tl_next < tl_count && near_of(tl_next) < te) {
                pull(near_of(tl_next)); // (they enter after s: the active ones keep their places)
                for (int i = 0; i < na; i++)
                    if (ta[i] > s)
                        te = min(te, ta[i]);
            }
            surf = false;
            ahead = false;
            for (int k = 0; k < ns; k++) {
                if (sa[k] > s) {
                    te = min(te, sa[k]);
                    ahead = true;
                } else if (s < sb[k]) {
                    surf = true;
                    te = min(te, sb[k]);
                }
            }
#if WMESH
            te = mt < te ? max(mt, s) : te; // the segment ends at the next mesh hit
            bool skip = nact == 0 && !surf && te < pf && mt > te;
#else
            bool skip = nact == 0 && !surf && te < pf;
#endif
            if (!skip || gap == 1)
                break;
            s = te;
            pull(s);
        }
#if WMESH
        if (na == 0 && tl_next >= tl_count && !surf && !ahead && mt > pf)
            break;
#else
        if (na == 0 && tl_next >= tl_count && !surf && !ahead)
            break;
#endif
        if ((nact > 0 || surf) && t < s)
            t = (ceil(s / dtj - jit) + jit) * dtj;
        // A volume alone is cast by march(); where several are (or a surface), overlap() steps
        // until one alone is awake, which march() casts up to where another wakes, and so on.
        bool single = nact == 1 && !surf && (WSURF == 0 || vols[act[one]].b.z == 0);
        int alone = single ? one : -1;
        float from = s, until = te;
        if (!single && (nact > 0 || surf))
            for (int i = 0; i < na; i++)
                wake[i] = -1e30;
        for (int k = 0; k < 1000000 && (single || nact > 0 || surf); k++) {
            if (alone >= 0) {
                march_one(alone, from, t, until);
                if (single || t >= te || ray_done())
                    break;
            }
            overlap(s, t, te, alone, until);
            if (alone < 0)
                break;
            from = t;
        }
        s = te;
#if WMESH
        // The mesh hits reached, in depth order after the samples before them.
        for (int k = 0; k < 64 && mt <= s && !ray_done(); k++) {
            OVER_MESH();
            mt = mesh_next(ray_o, ray_d, mt, pf, ray_view, mc);
            mc_nr = vec4(hit_n, hit_r);
        }
#endif
        pull(s);
        // The ray's end, found in this pass rather than at the top of another (which would
        // cost the body once more on llvmpipe).
        compact(s);
        bool more = na > 0 || tl_next < tl_count;
        for (int k = 0; k < ns; k++)
            more = more || s < sb[k];
#if WMESH
        more = more || mt <= pf;
#endif
        if (!more || s >= pf || ray_done())
            break;
    }
#if WMESH
    for (int k = 0; k < 64 && mt < pf && !ray_done(); k++) {
        OVER_MESH();
        mt = mesh_next(ray_o, ray_d, mt, pf, ray_view, mc);
        mc_nr = vec4(hit_n, hit_r);
    }
#endif
}
#endif

#if SHADOW_PASS
// ---- the shadow grid: one front of planes per dispatch (vv__trace_sweep() in
// render_trace.c does the same for the reference renderer) ----
layout(r32f, binding = 2) uniform image3D shadow_img;
uniform int sp_light, sp_front, sp_axis, sp_i0;

int seg_samples(float len)
{
    return int(clamp(ceil(len / (0.5 * sg_h)), 1.0, 32.0));
}

// Where the grid point p of plane ip looks back to (vv__trace_back()): q, and the plane index
// of q, or -1 when q is the light or off the grid.
int trace_back(int l, int ip, vec3 p, out vec3 q)
{
    int a = sp_axis, jp;
    if (tl_v[l].w != 0.0) {
        float da = tl_v[l][a] - p[a];
        if (abs(da) <= sg_h) {
            q = tl_v[l].xyz;
            return -1;
        }
        q = p + (tl_v[l].xyz - p) * (sg_h / abs(da));
        jp = ip + (da > 0.0 ? 1 : -1);
    } else {
        q = p + tl_v[l].xyz * (sg_h / abs(tl_v[l][a]));
        jp = ip + (tl_v[l][a] > 0.0 ? 1 : -1);
    }
    if (jp < 0 || jp >= sg_n[a])
        return -1;
    for (int k = 0; k < 3; k++) {
        if (k == a)
            continue;
        float u = (q[k] - sg_lo[k]) / sg_h;
        if (!(u >= 0.0 && u <= float(sg_n[k] - 1)))
            return -1;
    }
    return jp;
}

float grid_at(ivec3 g)
{
    return imageLoad(shadow_img, ivec3(g.x, g.y, g.z + sp_light * sg_n.z)).r;
}

// The volumes' transmittance of the segment p -> q (seg_volumes() in render_reference.c).
float seg_volumes(vec3 p, vec3 q)
{
    vec3 d = q - p;
    float len = length(d);
    if (len <= 0.0)
        return 1.0;
    int m = seg_samples(len);
    float ds = len / float(m), T = 1.0;
    for (int v = 0; v < nvol; v++) {
        vol_use(v, vec3(0.0, 0.0, 1.0));
        float vl = length(mat3(V.w2v) * d) / len;
        for (int j = 0; j < m && T > 0.0; j++) {
            vec3 x = p + d * ((float(j) + 0.5) / float(m));
            vec3 pv = (V.w2v * vec4(x, 1.0)).xyz;
            if (any(lessThan(pv, vec3(0.0))) || any(greaterThanEqual(pv, V.dims.xyz)))
                continue;
            if (CUTS != 0 && cut_away(pv))
                continue;
#if WSURF
            if (V.b.z > 0 && surf_eval(V.b.z - 1, x) < 0.0)
                continue;
#endif
            Node nd = node_at(descend(V.a.x, pv));
            if (nd.a.y == SLOT_EMPTY)
                continue;
            leaf_setup(nd);
            float val = sample_leaf(pv), al;
            if (mode == 2) {
                al = val >= iso ? 1.0 : 0.0;
            } else {
                float a0 = tf_row(val, 0).a;
                al = a0 > 0.0 ? 1.0 - pow(1.0 - a0, ds * vl) : 0.0;
            }
            T *= 1.0 - al;
        }
    }
    return T;
}

// The surfaces' and meshes' share (vv__trace_geometry()).
float seg_geometry(vec3 p, vec3 q)
{
    float T = 1.0;
#if WSURF
    for (int s = 0; s < nsurf; s++) {
        if (csg[20 * s + 18] != 0.0)
            continue;
        vec3 lo = vec3(csg[20 * s + 8], csg[20 * s + 9], csg[20 * s + 10]);
        vec3 hi = vec3(csg[20 * s + 11], csg[20 * s + 12], csg[20 * s + 13]);
        if (any(lessThan(min(p, q), lo)) || any(greaterThan(max(p, q), hi)))
            continue;
        if ((surf_eval(s, p) >= 0.0) != (surf_eval(s, q) >= 0.0))
            T *= 1.0 - csg[20 * s + 3];
    }
#endif
#if WMESH
    vec3 d = q - p;
    float len = length(d);
    if (len > 0.0) {
        d /= len;
        float tmin = 0.0;
        vec4 c;
        for (int k = 0; k < 16 && T > 0.0; k++) {
            float t = mesh_next(p, d, tmin, len, vec3(0.0, 0.0, 1.0), c);
            if (t > 1e29)
                break;
            T *= 1.0 - c.a;
            tmin = t;
        }
    }
#endif
    return T;
}

void main()
{
    int a = sp_axis, b = (a + 1) % 3, c = (a + 2) % 3;
    int nb = sg_n[b], nc = sg_n[c];
    int id = int(gl_GlobalInvocationID.x), side = id / (nb * nc), r = id - side * nb * nc;
    if (side > 1 || (sp_front == 0 && side == 1))
        return;
    int ip = sp_i0 + (side == 1 ? sp_front : -sp_front);
    if (ip < 0 || ip >= sg_n[a])
        return;
    ivec3 g;
    g[a] = ip;
    g[b] = r % nb;
    g[c] = r / nb;
    vec3 p = sg_lo + sg_h * vec3(g), q;
    int jp = trace_back(sp_light, ip, p, q);
    float prev = 1.0;
    if (jp >= 0) {
        float ub = (q[b] - sg_lo[b]) / sg_h, uc = (q[c] - sg_lo[c]) / sg_h;
        int ib = min(int(floor(ub)), sg_n[b] - 2), ic = min(int(floor(uc)), sg_n[c] - 2);
        float fb = ub - float(ib), fc = uc - float(ic);
        prev = 0.0;
        for (int e = 0; e < 4; e++) {
            ivec3 k;
            k[a] = jp;
            k[b] = ib + (e & 1);
            k[c] = ic + (e >> 1);
            prev += ((e & 1) != 0 ? fb : 1.0 - fb) * ((e >> 1) != 0 ? fc : 1.0 - fc) * grid_at(k);
        }
    }
    float T = prev * seg_volumes(p, q) * seg_geometry(p, q);
    imageStore(shadow_img, ivec3(g.x, g.y, g.z + sp_light * sg_n.z), vec4(T));
}
#else
void main()
{
    uint code = blocks[block0 + (gl_GlobalInvocationID.x >> 3)];
    uint lane = gl_GlobalInvocationID.x & 7u;
    ivec2 px = ivec2(code & 0xffffu, code >> 16) * ivec2(4, 2) + ivec2(lane & 3u, lane >> 2);
    if (code == 0xffffffffu || px.x >= image_size.x || px.y >= image_size.y)
        return;
    camera_ray(px, ray_o, ray_d);
    ray_view = -ray_d;
    acc = vec4(0.0);
    hit = false;
    first_id = uvec2(1u, 0u);
    nsamples = 0u;
    best_mip = -1.0;
    best_vol = -1;
    best_val = 0.0;
    na = 0;
    float jit = jitter != 0 ? jitter_hash(uint(px.x), uint(px.y)) : 0.0;
    // PARC: the ray runs from the near to the far distance.
    float pn = 0.0, pf = 1e30;
    if (parc != 0) {
        ivec2 q = ivec2(px.x, image_size.y - 1 - px.y);
        float zn = texelFetch(parc_near, q, 0).r;
        pn = zn * parc_tmax;
        pf = zn >= 1.0 ? 0.0 : texelFetch(parc_far, q, 0).r * parc_tmax;
    }
    if (clip_on != 0) {
        float c0, c1;
        if (ray_box(ray_o, ray_d, clip_lo, clip_hi, c0, c1)) {
            pn = max(pn, c0);
            pf = min(pf, c1);
        } else {
            pf = -1.0;
        }
    }
#if NVOL1
    // One volume: no lists, every array index constant (so that they stay in registers); the
    // samples from its entry on.
    vec3 a = (vols[one_vol].w2v * vec4(ray_o, 1.0)).xyz, u = mat3(vols[one_vol].w2v) * ray_d;
    float t0, t1;
    if (ray_box(a, u, vec3(0.0), vols[one_vol].dims.xyz, t0, t1) && t1 > max(t0, 0.0)) {
        act[0] = one_vol;
        ta[0] = max(t0, 0.0);
        tb[0] = min(t1, pf);
        vo_[0] = a;
        vl_[0] = u;
        vlen[0] = length(u);
        pk[0] = KEY_NONE;
        float dtj = step_vox / vlen[0];
        float t = ta[0] + dtj * jit;
        if (nvol > 1) {
            // Blocks of a world of several volumes: the world's grid from the eye (its finest
            // step), as world_ray() samples where this volume is alone.
            dtj = surf_step;
            t = (ceil(ta[0] / dtj - jit) + jit) * dtj;
        }
        // PARC or a clip box: the first sample of the same grid at or after the near distance.
        if (t < pn)
            t += ceil((pn - t) / dtj) * dtj;
        float s = max(ta[0], pn);
        if (s < tb[0])
            march_one(0, s, t, tb[0]);
    }
#else
    bounce_ray = false;
#if TRACE
    cur_w = 1.0;
    may_bounce = tr_bounces > 0;
    pend = false;
#endif
    world_ray(px, pn, pf, jit);
#if TRACE
    // Reflections: each reflected ray adds its colour over the background at its weight.
    vec4 prim = acc;
    uvec2 fid = first_id;
    for (int b = 1; b <= tr_bounces && pend && pend_w > 0.0; b++) {
        float wgt = pend_w;
        ray_o = pend_o;
        ray_d = pend_d;
        ray_view = -ray_d;
        cur_w = wgt;
        may_bounce = b < tr_bounces;
        pend = false;
        bounce_ray = true;
        acc = vec4(0.0);
        hit = false;
        na = 0;
        world_ray(px, 0.0, 1e30, jit);
        prim.rgb += wgt * (acc.rgb + (1.0 - acc.a) * tr_bg);
    }
    acc = prim;
    first_id = fid;
#endif
#endif
    if (mode == 1) {
        acc = vec4(0.0);
        if (best_vol >= 0 && best_val > 0.0) {
            vol_use(best_vol, ray_view);
            acc = vec4(tf_lookup(best_val).rgb, 1.0);
            // A ray clipped to a region (sort-last on several ranks): its maximum rides in
            // alpha, and the ranks' pixels are composited by the larger (apps/vv_mpi.c).
            if (clip_on != 0)
                acc.a = 1.0 + best_mip;
        }
    }
    if (nsamples > 0u)
        atomicAdd(feedback[total_bricks], nsamples);
    imageStore(out_image, px, acc);
    if (labels == 3)
        imageStore(ids_image, px, uvec4(first_id, 0u, 0u));
}
#endif
