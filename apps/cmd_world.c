/* volvault world check: validates a world file and describes what it holds. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "render_cli.h"

const char vv_usage_world[] =
    "usage: volvault world check WORLD.json\n"
    "\n"
    "Reads a world file (docs/WORLD.md), opens every store it names and loads every transfer\n"
    "function, and prints the volumes (store, grid, world box, priority, cuts, labels), lights,\n"
    "world cuts and view. A bad file gets one line naming the file and the JSON path of the bad\n"
    "field (for example 'scene.world.json: volumes[1].transform[0].matrix: is singular') and\n"
    "exit status 1.\n";

static const char *cut_name(const vv_cut *c)
{
    static const char *names[] = {"plane", "box", "sphere"};
    return c->type >= 0 && c->type <= 2 ? names[c->type] : "?";
}

int vv_cmd_world(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "world");
    const char *arg, *verb = NULL, *file = NULL;
    while ((arg = vv_args_next(&a)) != NULL && !a.bad) {
        if (arg[0] == '-' && arg[1] != '\0')
            return vv_args_fail(&a, "unknown option %s (see 'volvault help world')", arg);
        if (verb == NULL)
            verb = arg;
        else if (file == NULL)
            file = arg;
        else
            return vv_args_fail(&a, "one world file at a time");
    }
    if (a.bad)
        return 2;
    if (verb == NULL || strcmp(verb, "check") != 0 || file == NULL)
        return vv_args_fail(&a, "usage: volvault world check WORLD.json");
    vv_world_file *wf = calloc(1, sizeof *wf);
    if (wf == NULL) {
        vv_log_error("world: out of memory");
        return 1;
    }
    vv_error err = {0};
    if (vv_world_open(wf, file, &err) != VV_OK) {
        vv_log_error("world: %s", err.msg);
        free(wf);
        return 1;
    }
    const vv_world *w = &wf->world;
    double lo[3], hi[3];
    vv_world_box(w, lo, hi);
    printf("%s: %d volume(s), %d light(s)%s, %d world cut(s); world box (%g, %g, %g) .. (%g, "
           "%g, %g)%s%s\n",
           file, w->volume_count, w->light_count, w->light_count ? "" : " (a headlight)",
           w->cut_count, lo[0], lo[1], lo[2], hi[0], hi[1], hi[2], wf->space[0] ? " " : "",
           wf->space);
    if (wf->trace == 1) {
        vv_render_settings d;
        vv_render_settings_default(&d);
        printf("  ray traced: %d bounce(s), %s, shadow grid %d\n",
               wf->bounces >= 0 ? wf->bounces : d.bounces,
               wf->shadows == 0 ? "no shadows" : "shadows",
               wf->shadow_res >= 0 ? wf->shadow_res : d.shadow_res);
    }
    for (int i = 0; i < w->volume_count; i++) {
        const vv_volume_desc *v = &w->volumes[i];
        const vv_store_meta *m = vv_store_meta_get(v->store);
        double l[3], h[3];
        vv_world_volume_box(w, i, l, h);
        printf("  volumes[%d]%s%s: %s, %llux%llux%llu %s voxels of %g x %g x %g %s, box (%g, %g, "
               "%g) .. (%g, %g, %g), priority %d, %d cut(s)%s%s\n",
               i, wf->name[i][0] ? " " : "", wf->name[i], wf->store_path[i],
               (unsigned long long)m->dims[0], (unsigned long long)m->dims[1],
               (unsigned long long)m->dims[2], vv_type_name(m->ch[VV_CH_SCALAR].type),
               m->spacing[0], m->spacing[1], m->spacing[2], m->unit[0] ? m->unit : "mm", l[0],
               l[1], l[2], h[0], h[1], h[2], v->priority, v->cut_count,
               v->shading ? "" : ", unshaded", v->hidden ? ", hidden" : "");
        printf("    placed %s\n",
               wf->own_transform[i] ? "by its transform"
               : wf->placed[i]      ? (m->world.space[0] && strcmp(m->world.space, wf->space) != 0
                                           ? "by its store's transform, turned into the world's space"
                                           : "by its store's transform")
                                    : "at its own coordinates (the store gives voxel sizes only)");
        if (wf->lut[i])
            printf("    labels: %zu named id(s)%s%s%s, %s\n", m->label_count,
                   wf->labels_spec[i] ? ", overrides '" : "",
                   wf->labels_spec[i] ? wf->labels_spec[i] : "", wf->labels_spec[i] ? "'" : "",
                   m->ch[VV_CH_LABEL2].present ? "label and label2" : "one label channel");
        for (int k = 0; k < v->cut_count; k++)
            printf("    cut %d: %s, keeps the %s\n", k, cut_name(&v->cuts[k]),
                   v->cuts[k].keep_outside ? "outside" : "inside");
    }
    for (int k = 0; k < w->cut_count; k++)
        printf("  cuts[%d]: %s, keeps the %s\n", k, cut_name(&w->cuts[k]),
               w->cuts[k].keep_outside ? "outside" : "inside");
    for (int k = 0; k < w->mesh_count; k++) {
        const vv_world_mesh *ms = &w->meshes[k];
        const vv_mesh_geom *g = ms->geom;
        double ml[3] = {INFINITY, INFINITY, INFINITY}, mh[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (size_t i = 0; i < g->nv; i++)
            for (int c = 0; c < 3; c++) {
                const double *m = ms->matrix;
                double q = m[4 * c] * g->pos[3 * i] + m[4 * c + 1] * g->pos[3 * i + 1] +
                           m[4 * c + 2] * g->pos[3 * i + 2] + m[4 * c + 3];
                ml[c] = fmin(ml[c], q);
                mh[c] = fmax(mh[c], q);
            }
        printf("  meshes[%d]%s%s: %s, %zu triangles, %zu vertices, world box (%g, %g, %g) .. (%g, "
               "%g, %g), opacity %g, priority %d%s\n",
               k, ms->name[0] ? " " : "", ms->name, wf->mesh_path[k], g->nt, g->nv, ml[0], ml[1],
               ml[2], mh[0], mh[1], mh[2], ms->opacity, ms->priority,
               ms->hidden ? ", hidden" : "");
        for (int c = 0; c < ms->cut_count; c++)
            printf("    cut %d: %s, keeps the %s\n", c, cut_name(&ms->cuts[c]),
                   ms->cuts[c].keep_outside ? "outside" : "inside");
    }
    for (int k = 0; k < w->light_count; k++) {
        const vv_light *l = &w->lights[k];
        printf("  lights[%d]: %s (%g, %g, %g), intensity %g\n", k,
               l->directional ? "directional from" : "point at", l->vec[0], l->vec[1], l->vec[2],
               l->intensity);
    }
    if (wf->have_view)
        printf("  view: %dx%d, eye (%g, %g, %g), look-at (%g, %g, %g)%s\n", wf->view.width,
               wf->view.height, wf->view.eye[0], wf->view.eye[1], wf->view.eye[2],
               wf->view.center[0], wf->view.center[1], wf->view.center[2],
               wf->view.ortho ? ", orthographic" : "");
    else
        printf("  view: none (render's camera options, default orbit)\n");
    vv_world_file_free(wf);
    free(wf);
    return 0;
}
