#version 450
// The world ray caster: several volumes, each with its own placement, working set, TF,
// shading and cuts, in one front-to-back pass (docs/ALGORITHMS.md, "Many volumes").
// Samples are taken on one grid along the world ray, as fine as the finest volume the ray
// crosses; at each, every volume whose box holds it finds its leaf through the ropes and is
// sampled; overlaps resolve by priority (the highest priority's non-transparent samples
// win) and equal priorities blend. Where every volume the ray is in has an empty leaf, the
// ray jumps to the nearest leaf exit or volume entry. render_reference.c (reference_world)
// mirrors every step.

layout(local_size_x = 8, local_size_y = 8) in;

struct Vol {
    mat4 w2v;    // world -> level-0 voxel coordinates
    mat4 g2w;    // voxel-space gradient -> world axes (upper 3x3)
    vec4 dims;   // voxels, type_max in w
    vec4 shade;  // ka, kd, ks, shininess
    vec4 light;  // direction towards the light; w: 1 for a headlight
    vec4 lcolor; // light colour times intensity
    ivec4 a;     // root node, TF index, priority, shading on
    ivec4 b;     // first cut, cuts
};

struct Cut {
    mat4 m;      // voxel -> cut coordinates
    ivec4 kind;  // type (0 plane, 1 box, 2 sphere), keep outside
    vec4 a, b;
};

layout(std430, binding = 1) readonly buffer TF { vec4 tf[]; };      // 4096 per volume
layout(std430, binding = 2) buffer Feedback { uint feedback[]; };
// The volume records, read at every sample: a uniform block of VV_MAX_VOLUMES.
layout(std140, binding = 0) uniform Vols { Vol vols[VV_MAX_VOLUMES]; };
layout(std430, binding = 4) readonly buffer Cuts { Cut cuts[]; };
// Surfaces (vv_csg): per surface 20 floats (rgb, opacity, ka, kd, ks, shininess, bounds
// min, max, first op, ops, hidden, -), then per quadric 12 (10 coefficients, first
// perturbation, perturbations), per perturbation 2 (f, quadric), per op 2 (opcode, argument).
layout(std430, binding = 5) readonly buffer Csg { float csg[]; };
layout(rgba32f, binding = 0) uniform writeonly image2D out_image;
uniform sampler3D atlas;
uniform int nvol, mode, jitter;
uniform float step_vox, ert;
uniform int brick_apron, slot_edge;
uniform int cell_edge; // occupancy cells of the bricks (B / 4 voxels), 0 = none
uniform vec3 atlas_texels;
uniform uint frame, total_bricks;
uniform int nsurf, csg_quad0, csg_pert0, csg_op0;
// WSURF, WCUTS: 1 when the world has surfaces, cuts (render_gl.c compiles the variants). On
// llvmpipe a loop runs its body once even when no lane enters it, which would cost the
// surface and cut loops' reads at every step.
#ifndef WSURF
#define WSURF 1
#endif
#ifndef WCUTS
#define WCUTS 1
#endif
// PARC over all volumes (and the surfaces' bounds): near and far world distances per pixel
// as depth = distance / parc_tmax (GL rows bottom up); near 1 = nothing on this ray.
uniform int parc;
uniform sampler2D parc_near, parc_far;
uniform float parc_tmax;
uniform float surf_step;       // sample distance where only surfaces are (world units)
uniform int surf_headlight;    // surface shading: the world's first light or a headlight
uniform vec3 surf_light, surf_lcolor;
const int MAXS = 8;

const int SLOT_EMPTY = -1;
const int SLOT_UNIFORM = -2;
const int MAXA = 16; // volumes one ray can take part in

vec4 tf_at(int v, float value, float type_max)
{
    float x = clamp(value * (4095.0 / type_max), 0.0, 4095.0);
    int i = min(int(x), 4094);
    float f = x - float(i);
    int o = vols[v].a.y * 4096;
    return tf[o + i] + f * (tf[o + i + 1] - tf[o + i]);
}

// Value (stored units) at voxel position p of a leaf: a uniform leaf's value, or its brick
// in the atlas, clamped to the slot.
float sample_node(Node nd, vec3 p, float type_max)
{
    if (nd.a.y < 0)
        return nd.data.x;
    int s = nd.a.y;
    vec3 base = vec3(ivec3(s & 255, (s >> 8) & 255, s >> 16) * slot_edge);
    float sc = 1.0 / nd.data.w;
    vec3 c = base + float(brick_apron) + (p - nd.data.xyz) * sc;
    c = clamp(c, base + 0.5, base + float(slot_edge) - 0.5);
    return textureLod(atlas, c / atlas_texels, 0.0).r * type_max;
}

bool cut_away(int v, vec3 p)
{
    for (int k = 0; k < vols[v].b.y; k++) {
        Cut c = cuts[vols[v].b.x + k];
        if (cut_removes((c.m * vec4(p, 1.0)).xyz, c.kind.xy, c.a.xyz, c.b.xyz))
            return true;
    }
    return false;
}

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

// A surface hit between t - dt and t: bisection to the crossing, shaded with the gradient
// of F' (central differences); returns the crossing's t and the colour with its opacity.
float surf_hit(int s, vec3 o, vec3 d, float t, float dt, vec3 view, out vec4 c)
{
    float a = t - dt, b = t;
    for (int k = 0; k < 10; k++) {
        float m = 0.5 * (a + b);
        if (surf_eval(s, o + d * m) >= 0.0)
            b = m;
        else
            a = m;
    }
    vec3 p = o + d * b;
    float h = 0.25 * surf_step;
    vec3 g = vec3(surf_eval(s, p + vec3(h, 0, 0)) - surf_eval(s, p - vec3(h, 0, 0)),
                  surf_eval(s, p + vec3(0, h, 0)) - surf_eval(s, p - vec3(0, h, 0)),
                  surf_eval(s, p + vec3(0, 0, h)) - surf_eval(s, p - vec3(0, 0, h)));
    vec3 rgb = vec3(csg[20 * s], csg[20 * s + 1], csg[20 * s + 2]);
    float gl = length(g);
    if (gl > 0.0) {
        vec3 n = -g / gl; // outward: F' falls outside
        vec3 L = surf_headlight != 0 ? view : surf_light;
        vec3 H = L + view;
        float hn = length(H);
        float dd = abs(dot(n, L)), dh = hn > 0.0 ? abs(dot(n, H) / hn) : 0.0;
        rgb = (rgb * (csg[20 * s + 4] + csg[20 * s + 5] * dd) +
               vec3(csg[20 * s + 6] * pow(dh, csg[20 * s + 7]))) * surf_lcolor;
    }
    c = vec4(rgb, csg[20 * s + 3]);
    return b;
}

// The leaf holding p, from the leaf n the volume was in (-1: none yet): ropes across the
// faces p lies beyond, then down to a leaf.
int locate(int n, int root, vec3 p)
{
    if (n < 0)
        return descend(root, p);
    for (int g = 0; g < 64; g++) {
        vec4 b = node_box(n);
        bvec3 lo = lessThan(p, b.xyz), hi = greaterThanEqual(p, b.xyz + b.w);
        if (!any(lo) && !any(hi))
            return descend(n, p);
        int f = lo.x ? 0 : hi.x ? 1 : lo.y ? 2 : hi.y ? 3 : lo.z ? 4 : 5;
        int m = node_rope(n, f);
        if (m < 0)
            return descend(root, p);
        n = m;
    }
    return descend(root, p);
}

vec3 shade_vol(int v, vec3 rgb, vec3 g, vec3 view)
{
    vec3 gw = mat3(vols[v].g2w) * g;
    float gl = length(gw);
    float type_max = vols[v].dims.w;
    if (vols[v].a.w == 0 || gl < 1e-6 * type_max)
        return rgb;
    vec3 L = vols[v].light.w != 0.0 ? view : vols[v].light.xyz;
    vec3 H = L + view;
    float hn = length(H);
    float d = abs(dot(gw, L) / gl);
    float dh = hn > 0.0 ? abs(dot(gw, H) / (gl * hn)) : 0.0;
    vec4 k = vols[v].shade;
    return (rgb * (k.x + k.y * d) + vec3(k.z * pow(dh, k.w))) * vols[v].lcolor.rgb;
}

void main()
{
    ivec2 px = ivec2(gl_GlobalInvocationID.xy);
    if (px.x >= image_size.x || px.y >= image_size.y)
        return;
    vec3 o, d;
    camera_ray(px, o, d);
    vec3 view = -d;
    int act[MAXA], cur[MAXA];
    vec3 vo[MAXA], vl[MAXA];
    float ta[MAXA], tb[MAXA], len[MAXA];
    int na = 0;
    float tmin = 1e30, tmax = -1e30, dt = 1e30;
    // The volumes the ray crosses; past MAXA, the nearest MAXA (by entry) are kept.
    for (int v = 0; v < nvol; v++) {
        vec3 a = (vols[v].w2v * vec4(o, 1.0)).xyz, u = mat3(vols[v].w2v) * d;
        float t0, t1;
        if (!ray_box(a, u, vec3(0.0), vols[v].dims.xyz, t0, t1) || t1 <= max(t0, 0.0))
            continue;
        int slot = na;
        if (na == MAXA) {
            slot = 0;
            for (int k = 1; k < MAXA; k++)
                if (ta[k] > ta[slot])
                    slot = k;
            if (ta[slot] <= max(t0, 0.0))
                continue;
        } else {
            na++;
        }
        act[slot] = v;
        vo[slot] = a;
        vl[slot] = u;
        ta[slot] = max(t0, 0.0);
        tb[slot] = t1;
        len[slot] = length(u); // voxels per world unit along the ray
        cur[slot] = -1;
    }
    for (int i = 0; i < na; i++) {
        tmin = min(tmin, ta[i]);
        tmax = max(tmax, tb[i]);
        dt = min(dt, step_vox / len[i]);
    }
    // Surfaces: where the ray is within each one's bounds.
    float sa[MAXS], sb[MAXS], sprev[MAXS];
    for (int s = 0; s < (WSURF != 0 ? nsurf : 0); s++) {
        sa[s] = 1e30;
        sb[s] = -1e30;
        sprev[s] = 0.0;
        if (csg[20 * s + 18] != 0.0)
            continue;
        vec3 lo = vec3(csg[20 * s + 8], csg[20 * s + 9], csg[20 * s + 10]);
        vec3 hi = vec3(csg[20 * s + 11], csg[20 * s + 12], csg[20 * s + 13]);
        float t0, t1;
        if (!ray_box(o, d, lo, hi, t0, t1) || t1 <= max(t0, 0.0))
            continue;
        sa[s] = max(t0, 0.0);
        sb[s] = t1;
        tmin = min(tmin, sa[s]);
        tmax = max(tmax, t1);
    }
    if (dt > 1e29)
        dt = surf_step;
    vec4 acc = vec4(0.0);
    if (tmax < tmin) {
        imageStore(out_image, px, acc);
        return;
    }
    float pn = 0.0;
    if (parc != 0) {
        ivec2 q = ivec2(px.x, image_size.y - 1 - px.y);
        float zn = texelFetch(parc_near, q, 0).r;
        pn = zn * parc_tmax;
        tmax = min(tmax, texelFetch(parc_far, q, 0).r * parc_tmax);
        if (zn >= 1.0 || tmax <= max(tmin, pn)) {
            imageStore(out_image, px, acc);
            return;
        }
    }
    float t = tmin + (jitter != 0 ? dt * jitter_hash(uint(px.x), uint(px.y)) : 0.0);
    // PARC: the first sample of the same grid at or after the near distance.
    if (parc != 0 && t < pn)
        t += ceil((pn - t) / dt) * dt;
    float best_mip = -1.0;
    vec3 mip_rgb = vec3(0.0);
    uint nsamples = 0u;
    for (int guard = 0; guard < 1000000 && t < tmax && acc.a < ert; guard++) {
        int top = -2147483647;
        vec3 csum = vec3(0.0);
        float asum = 0.0, keep = 1.0;
        bool all_empty = true;
        float tnext = 1e30;
        // Surfaces entered since the last step, composited nearest first.
        float ht[MAXS];
        vec4 hc[MAXS];
        int nh = 0;
        for (int s = 0; s < (WSURF != 0 ? nsurf : 0); s++) {
            if (t < sa[s]) {
                tnext = min(tnext, sa[s]);
                continue;
            }
            if (t >= sb[s])
                continue;
            all_empty = false;
            float f = surf_eval(s, o + d * t);
            if (sprev[s] < 0.0 && f >= 0.0 && t - dt >= sa[s]) {
                vec4 c;
                float th = surf_hit(s, o, d, t, dt, view, c);
                int j = nh++;
                while (j > 0 && ht[j - 1] > th) {
                    ht[j] = ht[j - 1];
                    hc[j] = hc[j - 1];
                    j--;
                }
                ht[j] = th;
                hc[j] = c;
            }
            sprev[s] = f;
        }
        for (int j = 0; j < nh; j++) {
            acc = over(acc, hc[j]);
        }
        for (int i = 0; i < na; i++) {
            if (t < ta[i]) {
                tnext = min(tnext, ta[i]);
                continue;
            }
            if (t >= tb[i])
                continue;
            int v = act[i];
            vec3 p = vo[i] + vl[i] * t;
            int n = locate(cur[i], vols[v].a.x, p);
            Node nd = node_at(n);
            if (n != cur[i] && nd.a.z >= 0)
                feedback[nd.a.z] = frame; // once per leaf entered
            cur[i] = n;
            if (nd.a.y == SLOT_EMPTY) {
                // The leaf's exit along the ray.
                float tx = tb[i];
                for (int k = 0; k < 3; k++) {
                    if (vl[i][k] > 0.0)
                        tx = min(tx, (nd.box[k] + nd.box.w - vo[i][k]) / vl[i][k]);
                    else if (vl[i][k] < 0.0)
                        tx = min(tx, (nd.box[k] - vo[i][k]) / vl[i][k]);
                }
                tnext = min(tnext, tx);
                continue;
            }
            if (nd.a.y >= 0 && cell_edge > 0) {
                // An empty 4x4x4 cell of the brick under this volume's TF: nothing here either.
                float cell = float(cell_edge) * nd.data.w;
                ivec3 ci = clamp(ivec3(floor((p - nd.data.xyz) / cell)), ivec3(0), ivec3(3));
                int bit = ci.x + 4 * ci.y + 16 * ci.z;
                uint bits = uint(bit < 32 ? nd.r1.z : nd.r1.w);
                if (((bits >> uint(bit & 31)) & 1u) == 0u) {
                    vec3 clo = nd.data.xyz + vec3(ci) * cell;
                    float tc = tb[i];
                    for (int k = 0; k < 3; k++) {
                        if (vl[i][k] > 0.0)
                            tc = min(tc, (clo[k] + cell - vo[i][k]) / vl[i][k]);
                        else if (vl[i][k] < 0.0)
                            tc = min(tc, (clo[k] - vo[i][k]) / vl[i][k]);
                    }
                    tnext = min(tnext, tc);
                    continue;
                }
            }
            all_empty = false;
            if (WCUTS != 0 && vols[v].b.y > 0 && cut_away(v, p))
                continue;
            if (WSURF != 0 && vols[v].b.z > 0 && surf_eval(vols[v].b.z - 1, o + d * t) < 0.0)
                continue; // outside the surface that bounds this volume
            nsamples++;
            float type_max = vols[v].dims.w;
            float value = sample_node(nd, p, type_max);
            vec4 c = tf_at(v, value, type_max);
            if (mode == 1) {
                if (value / type_max > best_mip) {
                    best_mip = value / type_max;
                    mip_rgb = c.rgb;
                }
                continue;
            }
            if (c.a <= 0.0)
                continue;
            int prio = vols[v].a.z;
            if (prio < top)
                continue;
            if (prio > top) {
                top = prio;
                csum = vec3(0.0);
                asum = 0.0;
                keep = 1.0;
            }
            vec3 g = vec3(0.0);
            if (vols[v].a.w != 0) {
                float h = 0.5 * (nd.a.y >= 0 ? nd.data.w : 1.0);
                g = vec3(sample_node(nd, p + vec3(h, 0, 0), type_max) -
                             sample_node(nd, p - vec3(h, 0, 0), type_max),
                         sample_node(nd, p + vec3(0, h, 0), type_max) -
                             sample_node(nd, p - vec3(0, h, 0), type_max),
                         sample_node(nd, p + vec3(0, 0, h), type_max) -
                             sample_node(nd, p - vec3(0, 0, h), type_max)) /
                    (2.0 * h);
            }
            // Opacity per voxel of travel in this volume.
            float a = 1.0 - pow(1.0 - c.a, dt * len[i]);
            csum += a * shade_vol(v, c.rgb, g, view);
            asum += a;
            keep *= 1.0 - a;
        }
        if (asum > 0.0)
            acc = over(acc, vec4(csum / asum, 1.0 - keep));
        if (all_empty) {
            if (tnext >= 1e29)
                break;
            t += max(ceil((tnext - t) / dt), 1.0) * dt;
        } else {
            t += dt;
        }
    }
    if (mode == 1)
        acc = best_mip > 0.0 ? vec4(mip_rgb, 1.0) : vec4(0.0);
    if (nsamples > 0u)
        atomicAdd(feedback[total_bricks], nsamples);
    imageStore(out_image, px, acc);
}
