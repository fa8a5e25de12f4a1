/* render/: key-frame animation. Frames land on their keys exactly; orientation midpoints by
 * slerp (an orbit from azimuth 0 to 90 passes 45 at the same distance and elevation); easing;
 * TF points, cuts, lights and volume transforms interpolated; bad files named by field. */
#include "../vv_test.h"

#include <math.h>

#include "vv_render.h"

static const char doc[] =
    "{\"scene\": \"s.vv\", \"fps\": 12, \"size\": [64, 48], \"keyframes\": ["
    "{\"view\": {\"eye\": [0, -100, 0], \"center\": [0, 0, 0], \"up\": [0, 0, 1]}, \"steps\": 4,"
    " \"tf\": {\"points\": [[0, 0, 0, 0, 0], [1000, 1, 0, 0, 0.5]]},"
    " \"cuts\": [{\"type\": \"plane\", \"point\": [0, 0, 0], \"normal\": [1, 0, 0]}],"
    " \"lights\": [{\"direction\": [1, 0, 0], \"intensity\": 1}],"
    " \"volumes\": [{\"translate\": [0, 0, 0]}]},"
    "{\"view\": {\"eye\": [100, 0, 0], \"center\": [0, 0, 0], \"up\": [0, 0, 1], \"fov\": 40},"
    " \"steps\": 2, \"easing\": \"smooth\","
    " \"tf\": {\"points\": [[0, 0, 0, 0, 0], [2000, 0, 1, 0, 1]]},"
    " \"cuts\": [{\"type\": \"plane\", \"point\": [10, 0, 0], \"normal\": [0, 1, 0]}],"
    " \"lights\": [{\"direction\": [0, 1, 0], \"intensity\": 3}],"
    " \"volumes\": [{\"translate\": [10, 20, 30], \"rotate\": {\"axis\": [0, 0, 1], \"degrees\": 90},"
    " \"scale\": 3}], \"labels\": \"*:off,3:on\"},"
    "{\"view\": {\"eye\": [0, 0, 200], \"center\": [5, 5, 5], \"up\": [0, 1, 0]}}]}";

static double dist3(const double a[3], const double b[3])
{
    return sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                (a[2] - b[2]) * (a[2] - b[2]));
}

static void interpolation(void)
{
    vv_anim an;
    vv_error e = {0};
    REQUIRE_OK(vv_anim_parse(&an, doc, strlen(doc), "/x/a.json", &e), &e);
    CHECK_EQ(an.frames, 7);
    CHECK_EQ(an.fps, 12);
    CHECK(an.width == 64 && an.height == 48);
    CHECK(strcmp(an.scene, "/x/s.vv") == 0);
    /* Key frames exactly at their frames: 0, 4, 6. */
    static const int at[3] = {0, 4, 6};
    for (int k = 0; k < 3; k++) {
        vv_view v;
        vv_anim_view(&an, at[k], &v);
        double u;
        CHECK_EQ(vv_anim_key_at(&an, at[k], &u), k);
        CHECK(u == 0);
        CHECK(dist3(v.eye, an.keys[k].eye) == 0 && dist3(v.center, an.keys[k].center) == 0);
        CHECK(v.width == 64 && v.height == 48);
    }
    /* Frame 2: halfway from azimuth -90 (eye on -y) to 0 (eye on +x), linear: the eye at
     * 45 degrees between, 100 from the centre, in the z = 0 plane. */
    vv_view v;
    vv_anim_view(&an, 2, &v);
    double r = dist3(v.eye, v.center);
    printf("frame 2: eye (%.6f, %.6f, %.6f), distance %.9f\n", v.eye[0], v.eye[1], v.eye[2], r);
    CHECK(fabs(r - 100) < 1e-9);
    CHECK(fabs(v.eye[0] - 100 * cos(M_PI / 4)) < 1e-9 && fabs(v.eye[1] + 100 * sin(M_PI / 4)) < 1e-9);
    CHECK(fabs(v.eye[2]) < 1e-9 && fabs(v.up[2] - 1) < 1e-9);
    /* Frame 1: a quarter of the way (22.5 degrees). */
    vv_anim_view(&an, 1, &v);
    double ang = atan2(v.eye[1], v.eye[0]) * 180 / M_PI;
    CHECK(fabs(ang + 67.5) < 1e-9);
    /* Smooth easing on the second segment: frame 5 is at u = 0.5 (3/4 - 1/4 = 0.5). */
    double u;
    CHECK_EQ(vv_anim_key_at(&an, 5, &u), 1);
    CHECK(fabs(u - 0.5) < 1e-12);
    vv_anim_view(&an, 4, &v);
    CHECK(fabs(v.fov_deg - 40) < 1e-12); /* fov from 40 towards 30 (the last key's default) */
    vv_anim_view(&an, 6, &v);
    CHECK(fabs(v.fov_deg - 30) < 1e-12);
    vv_anim_view(&an, 5, &v);
    CHECK(fabs(v.fov_deg - 35) < 1e-12);
    /* Frame 2's state: TF points, cuts, lights, transforms halfway. */
    vv_anim_state_t *st = malloc(sizeof *st);
    CHECK_EQ(vv_anim_state(&an, 2, st), 0);
    CHECK(st->have_tf && st->tf_n == 2);
    CHECK(fabs(st->tf[1][0] - 1500) < 1e-9 && fabs(st->tf[1][1] - 0.5) < 1e-12 &&
          fabs(st->tf[1][4] - 0.75) < 1e-12);
    CHECK(st->have_cuts && st->cut_count == 1 && fabs(st->cuts[0].a[0] - 5) < 1e-12);
    double n = sqrt(st->cuts[0].b[0] * st->cuts[0].b[0] + st->cuts[0].b[1] * st->cuts[0].b[1]);
    CHECK(fabs(n - 1) < 1e-12 && fabs(st->cuts[0].b[0] - st->cuts[0].b[1]) < 1e-12);
    CHECK(st->have_lights && fabs(st->lights[0].intensity - 2) < 1e-12);
    CHECK(fabs(st->lights[0].vec[0] - st->lights[0].vec[1]) < 1e-12);
    CHECK(st->nxf == 1 && st->xf[0].set);
    CHECK(fabs(st->xf[0].t[2] - 15) < 1e-12 && fabs(st->xf[0].s[0] - 2) < 1e-12);
    /* Rotation halfway: 45 degrees about z. */
    double m[16];
    vv_anim_xform_matrix(&st->xf[0], m);
    double a = atan2(m[4], m[0]) * 180 / M_PI;
    printf("frame 2: rotation %.9f degrees about z, scale %.3f\n", a, st->xf[0].s[0]);
    CHECK(fabs(a - 45) < 1e-9);
    CHECK(st->labels == NULL); /* the overrides start at key 1 */
    /* Frame 5: key 1's state held (the last key gives none), labels from key 1. */
    CHECK_EQ(vv_anim_state(&an, 5, st), 1);
    CHECK(fabs(st->tf[1][0] - 2000) < 1e-12 && st->labels && strcmp(st->labels, "*:off,3:on") == 0);
    CHECK(fabs(st->lights[0].intensity - 3) < 1e-12);
    /* The last key's view: up and eye as given. */
    vv_anim_view(&an, 6, &v);
    CHECK(dist3(v.up, an.keys[2].up) == 0);
    free(st);
    /* Slerp itself: unit quaternions, midpoints of 0 and 120 degrees is 60. */
    double q0[4] = {1, 0, 0, 0}, q1[4] = {cos(M_PI / 3), 0, sin(M_PI / 3), 0}, q[4];
    vv_quat_slerp(q0, q1, 0.5, q);
    CHECK(fabs(q[0] - cos(M_PI / 6)) < 1e-12 && fabs(q[2] - sin(M_PI / 6)) < 1e-12);
    vv_anim_free(&an);
}

/* Each bad file: one error naming the file and the field. */
static void refusals(void)
{
    static const struct {
        const char *text, *want;
    } bad[] = {
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}, \"steps\": 0},"
         " {\"view\": {\"orbit\": [0, 0, 1]}}]}",
         "keyframes[0].steps: wants a whole number of frames, 1..100000"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}},"
         " {\"view\": {\"orbit\": [0, 0, 1]}}]}",
         "keyframes[0].steps: missing"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}, \"step\": 3}]}",
         "keyframes[0].step: unknown field"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}, \"steps\": 3}]}",
         "keyframes[0].steps: the last key frame has no steps"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"steps\": 3}, {\"view\": {}}]}",
         "keyframes[0].view: missing"},
        {"{\"scene\": \"s.vv\", \"frames\": 3, \"keyframes\": []}", "frames: unknown field"},
        {"{\"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}}]}", "scene: wants the path"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}, \"easing\": \"in\","
         " \"steps\": 2}, {\"view\": {\"orbit\": [0, 0, 1]}}]}",
         "keyframes[0].easing: wants"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"eye\": [0, 0]}}]}",
         "keyframes[0].view.eye: wants 3 numbers"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}, \"volumes\":"
         " [{\"rotate\": {\"axis\": [0, 0, 0], \"degrees\": 3}}]}]}",
         "keyframes[0].volumes[0].rotate: axis is the zero vector"},
        {"{\"scene\": \"s.vv\", \"size\": [10, 10], \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}}]}",
         "size: wants [width, height] in 16..8192"},
        {"{\"scene\": \"s.vv\", \"keyframes\": [{\"view\": {\"orbit\": [0, 0, 1]}, \"tf\": {\"points\":"
         " [[0, 0, 0, 0]]}}]}",
         "keyframes[0].tf: wants a TF object with 2..256 points"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        vv_anim an;
        vv_error e = {0};
        CHECK_EQ(vv_anim_parse(&an, bad[i].text, strlen(bad[i].text), "a.json", &e), VV_EFORMAT);
        int ok = strstr(e.msg, bad[i].want) != NULL && strncmp(e.msg, "a.json: ", 8) == 0;
        if (!ok)
            printf("case %zu: %s\n", i, e.msg);
        CHECK(ok);
    }
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"interpolation", interpolation},
        {"refusals", refusals},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
