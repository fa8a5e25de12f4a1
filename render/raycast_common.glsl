// Shared parts of the ray caster (raycast.comp.glsl): the working-set
// node, the camera and its rays, the jitter hash, slab tests, the descent to a leaf and the
// cut test.
// render_gl.c inserts it after each shader's #version line and defines.

struct Node {
    ivec4 a;   // child, slot, brick id, level
    ivec4 r0;  // ropes -x +x -y +y
    ivec4 r1;  // ropes -z +z, occupancy bits 0..31 and 32..63 of the data brick's cells
    vec4 box;  // min corner (level-0 voxels), edge
    vec4 data; // data brick origin, voxel size; uniform leaves: value in x
};

// The nodes as five RGBA32I texels each (a, r0, r1, box, data; the floats by their bits): a
// texel fetch is a vectorised gather on llvmpipe, where a storage buffer read of the same
// words costs about twice as much.
uniform isamplerBuffer node_tex;

Node node_at(int n)
{
    int b = 5 * n;
    Node r;
    r.a = texelFetch(node_tex, b);
    r.r0 = texelFetch(node_tex, b + 1);
    r.r1 = texelFetch(node_tex, b + 2);
    r.box = intBitsToFloat(texelFetch(node_tex, b + 3));
    r.data = intBitsToFloat(texelFetch(node_tex, b + 4));
    return r;
}

vec4 node_box(int n)
{
    return intBitsToFloat(texelFetch(node_tex, 5 * n + 3));
}

// The rope of face f (0 -x, 1 +x, ... 5 +z).
int node_rope(int n, int f)
{
    ivec4 r = texelFetch(node_tex, 5 * n + 1 + (f >> 2));
    int k = f & 3;
    return k == 0 ? r.x : k == 1 ? r.y : k == 2 ? r.z : r.w;
}

uniform vec3 cam_eye, cam_right, cam_up, cam_fwd, cam_center;
uniform int cam_type;        // 0 perspective, 1 orthographic, 2 light-field projector
uniform vec4 cam_win;        // half width, half height, centre x, y of the image window
uniform vec4 cam_hpo;        // emitter x, emitter distance, viewer distance, viewer height
uniform vec3 cam_hpo_half;   // half screen width, half height (mm), world units per mm
uniform ivec2 image_size;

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

// Front to back: what acc holds, over a sample of colour s.rgb and opacity s.a behind it.
vec4 over(vec4 acc, vec4 s)
{
    float w = (1.0 - acc.a) * s.a;
    return vec4(acc.rgb + w * s.rgb, acc.a + w);
}

int descend(int n, vec3 p)
{
    int c = texelFetch(node_tex, 5 * n).x;
    while (c >= 0) {
        vec4 b = node_box(n);
        float h = 0.5 * b.w;
        int k = int(p.x >= b.x + h) | (int(p.y >= b.y + h) << 1) | (int(p.z >= b.z + h) << 2);
        n = c + k;
        c = texelFetch(node_tex, 5 * n).x;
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

// The pixel's ray; vv__cam_ray() in render_view.c is the same arithmetic.
void camera_ray(ivec2 px, out vec3 o, out vec3 d)
{
    float x = 2.0 * (float(px.x) + 0.5) / float(image_size.x) - 1.0;
    float y = 1.0 - 2.0 * (float(px.y) + 0.5) / float(image_size.y);
    if (cam_type == 1) {
        o = cam_eye + (x * cam_win.x + cam_win.z) * cam_right + (y * cam_win.y + cam_win.w) * cam_up;
        d = cam_fwd;
    } else if (cam_type == 2) {
        float sx = x * cam_hpo_half.x, sy = y * cam_hpo_half.y;
        float xv = sx + (sx - cam_hpo.x) / cam_hpo.y * cam_hpo.z;
        o = cam_center + cam_hpo_half.z * (xv * cam_right + cam_hpo.w * cam_up - cam_hpo.z * cam_fwd);
        d = normalize((sx - xv) * cam_right + (sy - cam_hpo.w) * cam_up + cam_hpo.z * cam_fwd);
    } else {
        o = cam_eye;
        d = normalize(cam_fwd + (x * cam_win.x + cam_win.z) * cam_right +
                      (y * cam_win.y + cam_win.w) * cam_up);
    }
}

// Whether a cut removes a point q given in the cut's coordinates: kind.x the type (0 plane,
// 1 box, 2 sphere), kind.y keep outside (vv__cut_away() in render_private.h).
bool cut_removes(vec3 q, ivec2 kind, vec3 a, vec3 b)
{
    bool inside;
    if (kind.x == 0) {
        inside = dot(q - a, b) <= 0.0;
    } else if (kind.x == 1) {
        inside = all(greaterThanEqual(q, a)) && all(lessThanEqual(q, b));
    } else {
        vec3 e = q - a;
        inside = dot(e, e) <= b.x * b.x;
    }
    return inside == (kind.y != 0);
}
