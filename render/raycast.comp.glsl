#version 450
// Stackless ray caster over the per-frame rope octree (paper 002; ALGORITHMS.md). One
// invocation per pixel: find the entry leaf once, sample each leaf's brick from entry to exit,
// follow the exit face's rope. The CPU reference (render_reference.c) mirrors every step.

layout(local_size_x = 16, local_size_y = 16) in;

struct Node {
    ivec4 a;   // child, slot, brick id, level
    ivec4 r0;  // ropes -x +x -y +y
    ivec4 r1;  // ropes -z +z, occupancy bits 0..31 and 32..63 of the data brick's cells
    vec4 box;  // min corner (level-0 voxels), edge
    vec4 data; // data brick origin, voxel size; uniform leaves: value in x
};

layout(std430, binding = 0) readonly buffer Nodes { Node nodes[]; };
layout(std430, binding = 1) readonly buffer TF { vec4 tf[]; };
layout(std430, binding = 2) buffer Feedback { uint feedback[]; };
layout(rgba32f, binding = 0) uniform writeonly image2D out_image;
uniform sampler3D atlas;
uniform sampler3D grad_atlas; // packed gradients of level-0 bricks, when stored
uniform int have_gradient;
uniform float gradient_scale; // magnitude byte 1.0 -> value units per voxel

uniform vec3 cam_eye, cam_right, cam_up, cam_fwd;
uniform float cam_tan_half, cam_aspect, cam_ortho_half_h;
uniform int cam_ortho;
uniform ivec2 image_size;
uniform vec3 vol_translate, vol_spacing, vol_dims;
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
const int mode = MODE;
const int shading = SHADING;
uniform float step_vox, ert, iso, type_max;
uniform int jitter;
uniform float ka, kd, ks, shininess;
uniform vec3 inv_spacing;
uniform vec3 bnd;
uniform float view_dep;
uniform int headlight;
uniform vec3 light_dir, light_color;
uniform uint frame;
uniform uint total_bricks; // feedback[total_bricks] counts the samples taken

const int SLOT_EMPTY = -1;
const int SLOT_UNIFORM = -2;
const float EPS = 1e-3;

float jitter_hash(uint x, uint y)
{
    uint h = x * 0x8da6b343u ^ y * 0xd8163841u;
    h ^= h >> 15;
    h *= 0x2c1b3c6du;
    h ^= h >> 12;
    h *= 0x297a2d39u;
    h ^= h >> 15;
    return float(h >> 8) * (1.0 / 16777216.0);
}

vec4 tf_lookup(float v)
{
    float x = clamp(v * (4095.0 / type_max), 0.0, 4095.0);
    int i = min(int(x), 4094);
    float f = x - float(i);
    return tf[i] + f * (tf[i + 1] - tf[i]);
}

// Sampling state of the current leaf: texture coordinate = p * tc_scale + tc_off, clamped to
// the slot; a uniform leaf holds its value instead.
bool leaf_uniform;
bool leaf_level0;
float leaf_value;
float tc_scale;
vec3 tc_off, tc_lo, tc_hi;

void leaf_setup(Node nd)
{
    leaf_uniform = nd.a.y == SLOT_UNIFORM;
    leaf_value = nd.data.x;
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
}

// Value (stored units) at level-0 voxel position p in the current leaf.
float sample_leaf(vec3 p)
{
    if (leaf_uniform)
        return leaf_value;
    vec3 c = clamp(p * (tc_scale / atlas_texels) + tc_off, tc_lo, tc_hi);
    return textureLod(atlas, c, 0.0).r * type_max;
}

// The stored gradient (5x5x5 Sobel at level 0) where the leaf draws level-0 data, else
// central differences at h = 0.5 voxels of the data's level (within the one-voxel apron).
vec3 gradient(vec3 p, float v, float h)
{
    if (have_gradient != 0 && leaf_level0 && !leaf_uniform) {
        vec3 c = clamp(p * (tc_scale / atlas_texels) + tc_off, tc_lo, tc_hi);
        vec4 q = textureLod(grad_atlas, c, 0.0);
        vec3 n = q.rgb * 2.0 - 1.0;
        float nl = length(n);
        return nl > 0.0 ? n / nl * (q.a * gradient_scale) : vec3(0.0);
    }
    return vec3(sample_leaf(p + vec3(h, 0, 0)) - sample_leaf(p - vec3(h, 0, 0)),
                sample_leaf(p + vec3(0, h, 0)) - sample_leaf(p - vec3(0, h, 0)),
                sample_leaf(p + vec3(0, 0, h)) - sample_leaf(p - vec3(0, 0, h))) /
           (2.0 * h);
}

// Blinn-Phong, two-sided, with the headlight (L = H = V) or the world's light; no shading
// where the gradient vanishes.
vec3 shade(vec3 rgb, vec3 g, vec3 view)
{
    vec3 gw = g * inv_spacing;
    float gl = length(gw);
    if (shading == 0 || gl < 1e-6 * type_max)
        return rgb;
    vec3 L = headlight != 0 ? view : light_dir;
    vec3 H = L + view;
    float hn = length(H);
    float d = abs(dot(gw, L) / gl);
    float dh = hn > 0.0 ? abs(dot(gw, H) / (gl * hn)) : 0.0;
    return (rgb * (ka + kd * d) + vec3(ks * pow(dh, shininess))) * light_color;
}

int descend(int n, vec3 p)
{
    while (nodes[n].a.x >= 0) {
        vec4 b = nodes[n].box;
        float h = 0.5 * b.w;
        int k = int(p.x >= b.x + h) | (int(p.y >= b.y + h) << 1) | (int(p.z >= b.z + h) << 2);
        n = nodes[n].a.x + k;
    }
    return n;
}

bool ray_box(vec3 o, vec3 u, vec3 lo, vec3 hi, out float t0, out float t1)
{
    float a = -1e30, b = 1e30;
    for (int k = 0; k < 3; k++) {
        if (u[k] == 0.0) {
            if (o[k] < lo[k] || o[k] > hi[k])
                return false;
            continue;
        }
        float inv = 1.0 / u[k];
        float ta = (lo[k] - o[k]) * inv, tb = (hi[k] - o[k]) * inv;
        if (ta > tb) {
            float t = ta;
            ta = tb;
            tb = t;
        }
        a = max(a, ta);
        b = min(b, tb);
    }
    t0 = a;
    t1 = b;
    return a <= b;
}

void main()
{
    ivec2 px = ivec2(gl_GlobalInvocationID.xy);
    if (px.x >= image_size.x || px.y >= image_size.y)
        return;
    float x = 2.0 * (float(px.x) + 0.5) / float(image_size.x) - 1.0;
    float y = 1.0 - 2.0 * (float(px.y) + 0.5) / float(image_size.y);
    vec3 o, d;
    if (cam_ortho != 0) {
        o = cam_eye + x * cam_ortho_half_h * cam_aspect * cam_right + y * cam_ortho_half_h * cam_up;
        d = cam_fwd;
    } else {
        o = cam_eye;
        d = normalize(cam_fwd + x * cam_tan_half * cam_aspect * cam_right +
                      y * cam_tan_half * cam_up);
    }
    // Level-0 voxel space: origin and unit direction; t counts voxels along the ray.
    vec3 vo = (o - vol_translate) / vol_spacing;
    vec3 vu = normalize(d / vol_spacing);
    vec3 view = -d;
    vec4 acc = vec4(0.0);
    float t0, t1;
    if (!ray_box(vo, vu, vec3(0.0), vol_dims, t0, t1) || t1 <= max(t0, 0.0)) {
        imageStore(out_image, px, acc);
        return;
    }
    t0 = max(t0, 0.0);
    float dt = step_vox;
    float t = t0 + (jitter != 0 ? dt * jitter_hash(uint(px.x), uint(px.y)) : 0.0);
    float vmax = 0.0;
    bool hit = false;
    uint nsamples = 0u;
    float rb0, rb1;
    vec4 rootb = nodes[0].box;
    ray_box(vo, vu, rootb.xyz, rootb.xyz + rootb.w, rb0, rb1);
    float tcur = max(t0, rb0);
    int n = descend(0, vo + vu * (tcur + EPS));
    for (int guard = 0; guard < 65536; guard++) {
        Node nd = nodes[n];
        float tx = 1e30;
        int face = -1;
        for (int a = 0; a < 3; a++) {
            if (vu[a] > 0.0) {
                float te = (nd.box[a] + nd.box.w - vo[a]) / vu[a];
                if (te < tx) {
                    tx = te;
                    face = 2 * a + 1;
                }
            } else if (vu[a] < 0.0) {
                float te = (nd.box[a] - vo[a]) / vu[a];
                if (te < tx) {
                    tx = te;
                    face = 2 * a;
                }
            }
        }
        tx = max(tx, tcur);
        float te = min(tx, t1);
        if (nd.a.z >= 0 && acc.a < ert)
            feedback[nd.a.z] = frame;
        leaf_setup(nd);
        if (nd.a.y == SLOT_EMPTY) {
            if (t < te)
                t += ceil((te - t) / dt) * dt;
        } else {
            float h = 0.5 * (nd.a.y == SLOT_UNIFORM ? 1.0 : nd.data.w);
            // Sample in voxels of the data's level (progressive frames draw coarse data).
            if (nd.a.y >= 0)
                dt = step_vox * nd.data.w;
            float cell = float(cell_edge) * nd.data.w;
            bool leap = nd.a.y >= 0 && cell_edge > 0;
            while (t < te) {
                vec3 p = vo + vu * t;
                if (leap) {
                    // Empty-space leaping inside the brick: a 4x4x4 grid of cells whose value
                    // range the TF makes transparent is crossed without sampling.
                    ivec3 ci = clamp(ivec3(floor((p - nd.data.xyz) / cell)), ivec3(0), ivec3(3));
                    int bit = ci.x + 4 * ci.y + 16 * ci.z;
                    uint bits = uint(bit < 32 ? nd.r1.z : nd.r1.w);
                    if (((bits >> uint(bit & 31)) & 1u) == 0u) {
                        vec3 clo = nd.data.xyz + vec3(ci) * cell;
                        float tc = 1e30;
                        for (int a = 0; a < 3; a++) {
                            if (vu[a] > 0.0)
                                tc = min(tc, (clo[a] + cell - vo[a]) / vu[a]);
                            else if (vu[a] < 0.0)
                                tc = min(tc, (clo[a] - vo[a]) / vu[a]);
                        }
                        tc = min(tc, te);
                        t += max(ceil((tc - t) / dt), 1.0) * dt;
                        continue;
                    }
                }
                float v = sample_leaf(p);
                nsamples++;
                if (mode == 1) {
                    vmax = max(vmax, v);
                } else if (mode == 2) {
                    if (v >= iso) {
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
                        acc = vec4(shade(c.rgb, gradient(ph, sample_leaf(ph), h), view), 1.0);
                        hit = true;
                        break;
                    }
                } else {
                    vec4 c = tf_lookup(v);
                    if (c.a > 0.0) {
                        vec3 g = shading != 0 || mode == 3 ? gradient(p, v, h) : vec3(0.0);
                        if (mode == 3) {
                            vec3 gw = g * inv_spacing;
                            float gl = length(gw);
                            float gm = min(length(g) / (0.25 * type_max), 1.0);
                            float vd = gl > 1e-6 * type_max ? 1.0 - abs(dot(gw / gl, view)) : 1.0;
                            c.a = min(c.a * (bnd.x + bnd.y * pow(gm, bnd.z)) * pow(vd, view_dep),
                                      1.0);
                        }
                        vec3 rgb = shade(c.rgb, g, view);
                        float a = 1.0 - pow(1.0 - c.a, dt);
                        acc.rgb += (1.0 - acc.a) * a * rgb;
                        acc.a += (1.0 - acc.a) * a;
                        if (acc.a >= ert)
                            break;
                    }
                }
                t += dt;
            }
        }
        if (hit || acc.a >= ert || tx >= t1 || face < 0)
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
}
