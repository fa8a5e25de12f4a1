/* The meta record: a JSON document under key "meta" of the meta database. */
#include "store_private.h"

#include <jansson.h>
#include <stdlib.h>
#include <string.h>

int vv_store_levels_for(const uint64_t dims[3], uint32_t brick)
{
    int levels = 1;
    uint64_t d[3] = {dims[0], dims[1], dims[2]};
    while ((d[0] > brick || d[1] > brick || d[2] > brick) && levels < VV_MAX_LEVELS) {
        for (int a = 0; a < 3; a++)
            d[a] = (d[a] + 1) / 2;
        levels++;
    }
    return levels;
}

void vv_store_meta_layout(vv_store_meta *m)
{
    for (int c = 0; c < VV_CH_COUNT; c++) {
        for (int l = 0; l < m->levels && l < VV_MAX_LEVELS; l++) {
            vv_level_info *li = &m->ch[c].level[l];
            for (int a = 0; a < 3; a++) {
                uint64_t d = m->dims[a];
                for (int k = 0; k < l; k++)
                    d = (d + 1) / 2;
                li->dims[a] = d;
                li->grid[a] = (uint32_t)((d + m->brick - 1) / m->brick);
            }
        }
    }
}

const vv_label *vv_store_label_find(const vv_store_meta *m, uint32_t id)
{
    for (size_t i = 0; i < m->label_count; i++)
        if (m->labels[i].id == id)
            return &m->labels[i];
    return NULL;
}

int vv_store_meta_copy(vv_store_meta *dst, const vv_store_meta *src)
{
    *dst = *src;
    dst->labels = NULL;
    if (src->label_count) {
        dst->labels = malloc(src->label_count * sizeof *dst->labels);
        if (dst->labels == NULL) {
            dst->label_count = 0;
            return VV_ENOMEM;
        }
        memcpy(dst->labels, src->labels, src->label_count * sizeof *dst->labels);
    }
    return VV_OK;
}

void vv_store_meta_free(vv_store_meta *m)
{
    if (m == NULL)
        return;
    free(m->labels);
    m->labels = NULL;
    m->label_count = 0;
}

json_t *vv_transform_json(const vv_transform *t)
{
    json_t *w = json_object(), *mat = json_array();
    for (int k = 0; k < 12; k++)
        json_array_append_new(mat, json_real(t->m[k]));
    json_object_set_new(w, "matrix", mat);
    json_object_set_new(w, "space", json_string(t->space));
    json_object_set_new(w, "known", json_boolean(t->known));
    return w;
}

static json_t *u64_array(const uint64_t *v, int n)
{
    json_t *a = json_array();
    for (int i = 0; i < n; i++)
        json_array_append_new(a, json_integer((json_int_t)v[i]));
    return a;
}

char *vv__meta_to_json(const vv_store_meta *m)
{
    json_t *root = json_object();
    json_object_set_new(root, "format", json_integer(m->format_version));
    json_object_set_new(root, "dims", u64_array(m->dims, 3));
    json_t *sp = json_array();
    for (int a = 0; a < 3; a++)
        json_array_append_new(sp, json_real(m->spacing[a]));
    json_object_set_new(root, "spacing", sp);
    json_object_set_new(root, "unit", json_string(m->unit));
    if (m->world.known) {
        json_t *w = json_object(), *mat = json_array();
        for (int k = 0; k < 12; k++)
            json_array_append_new(mat, json_real(m->world.m[k]));
        json_object_set_new(w, "matrix", mat);
        json_object_set_new(w, "space", json_string(m->world.space));
        json_object_set_new(root, "world", w);
    }
    json_object_set_new(root, "brick", json_integer(m->brick));
    json_object_set_new(root, "apron", json_integer(m->apron));
    json_object_set_new(root, "codec", json_string(vv_codec_name(m->codec ? m->codec
                                                                          : VV_CODEC_LZO1X1)));
    if (m->filter[0])
        json_object_set_new(root, "filter", json_string(m->filter));
    json_object_set_new(root, "levels", json_integer(m->levels));
    json_object_set_new(root, "state", json_string(m->state));
    json_t *chs = json_array();
    for (int c = 0; c < VV_CH_COUNT; c++) {
        const vv_channel_info *ci = &m->ch[c];
        if (!ci->present)
            continue;
        json_t *o = json_object();
        json_object_set_new(o, "name", json_string(vv_channel_name(c)));
        json_object_set_new(o, "type", json_string(vv_type_name(ci->type)));
        json_object_set_new(o, "source_type", json_string(vv_type_name(ci->source_type)));
        if (ci->value_type != VV_TYPE_UNKNOWN && ci->value_type != ci->source_type)
            json_object_set_new(o, "value_type", json_string(vv_type_name(ci->value_type)));
        json_object_set_new(o, "levels", json_integer(ci->levels));
        json_object_set_new(o, "scale", json_real(ci->scale));
        json_object_set_new(o, "offset", json_real(ci->offset));
        json_object_set_new(o, "min", json_integer(ci->vmin));
        json_object_set_new(o, "max", json_integer(ci->vmax));
        json_object_set_new(o, "gradient_max", json_real(ci->gradient_max));
        json_object_set_new(o, "source", json_string(ci->source));
        json_t *lv = json_array();
        for (int l = 0; l < ci->levels; l++) {
            const vv_level_info *li = &ci->level[l];
            json_t *e = json_object();
            json_object_set_new(e, "stored", json_integer((json_int_t)li->stored));
            json_object_set_new(e, "uniform", json_integer((json_int_t)li->uniform));
            json_object_set_new(e, "absent", json_integer((json_int_t)li->absent));
            json_object_set_new(e, "raw_bytes", json_integer((json_int_t)li->raw_bytes));
            json_object_set_new(e, "db_bytes", json_integer((json_int_t)li->db_bytes));
            json_array_append_new(lv, e);
        }
        json_object_set_new(o, "level_stats", lv);
        json_array_append_new(chs, o);
    }
    json_object_set_new(root, "channels", chs);
    json_t *labels = json_array();
    for (size_t i = 0; i < m->label_count; i++) {
        const vv_label *lb = &m->labels[i];
        json_t *e = json_object();
        json_object_set_new(e, "id", json_integer(lb->id));
        json_object_set_new(e, "name", json_string(lb->name));
        if (lb->has_rgb)
            json_object_set_new(e, "rgb", json_pack("[iii]", lb->rgb[0], lb->rgb[1], lb->rgb[2]));
        json_array_append_new(labels, e);
    }
    json_object_set_new(root, "labels", labels);
    char *text = json_dumps(root, JSON_COMPACT);
    json_decref(root);
    return text;
}

static int get_int(json_t *o, const char *k, json_int_t lo, json_int_t hi, json_int_t *out)
{
    json_t *v = json_object_get(o, k);
    if (!json_is_integer(v) || json_integer_value(v) < lo || json_integer_value(v) > hi)
        return -1;
    *out = json_integer_value(v);
    return 0;
}

static int get_str(json_t *o, const char *k, char *out, size_t cap)
{
    json_t *v = json_object_get(o, k);
    if (!json_is_string(v))
        return -1;
    snprintf(out, cap, "%s", json_string_value(v));
    return 0;
}

int vv__meta_from_json(vv_store_meta *m, const char *text, size_t len, vv_error *err)
{
    json_error_t je;
    json_t *root = json_loadb(text, len, 0, &je);
    if (root == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "meta record is not JSON: %s", je.text);
    memset(m, 0, sizeof *m);
    json_int_t v = 0;
    int bad = 0;
    bad |= get_int(root, "format", 1, 1000, &v);
    m->format_version = (int)v;
    json_t *dims = json_object_get(root, "dims");
    json_t *sp = json_object_get(root, "spacing");
    if (!json_is_array(dims) || json_array_size(dims) != 3 || !json_is_array(sp) ||
        json_array_size(sp) != 3) {
        bad = 1;
    } else {
        for (size_t a = 0; a < 3; a++) {
            json_t *d = json_array_get(dims, a);
            if (!json_is_integer(d) || json_integer_value(d) < 1 ||
                json_integer_value(d) > (1 << 21))
                bad = 1;
            else
                m->dims[a] = (uint64_t)json_integer_value(d);
            m->spacing[a] = json_number_value(json_array_get(sp, a));
        }
    }
    bad |= get_str(root, "unit", m->unit, sizeof m->unit);
    bad |= get_int(root, "brick", 2, 1024, &v);
    m->brick = (uint32_t)v;
    bad |= get_int(root, "apron", 0, 16, &v);
    m->apron = (uint32_t)v;
    bad |= get_int(root, "levels", 1, VV_MAX_LEVELS, &v);
    m->levels = (int)v;
    bad |= get_str(root, "state", m->state, sizeof m->state);
    m->codec = VV_CODEC_LZO1X1;
    char codec[16];
    if (json_object_get(root, "codec") != NULL &&
        (get_str(root, "codec", codec, sizeof codec) || vv_codec_parse(codec, &m->codec)))
        bad = 1;
    m->filter[0] = '\0';
    if (json_object_get(root, "filter") != NULL)
        bad |= get_str(root, "filter", m->filter, sizeof m->filter);
    m->complete = strcmp(m->state, "complete") == 0;
    /* Format 2 adds the index-to-world transform; a store without one (format 1, or a scan
     * that gave only voxel sizes) is placed by its spacing. */
    vv_transform_from_spacing(&m->world, m->spacing);
    json_t *w = json_object_get(root, "world");
    if (w != NULL) {
        json_t *mat = json_object_get(w, "matrix");
        if (!json_is_array(mat) || json_array_size(mat) != 12 ||
            get_str(w, "space", m->world.space, sizeof m->world.space))
            bad = 1;
        for (size_t k = 0; !bad && k < 12; k++) {
            json_t *e = json_array_get(mat, k);
            if (!json_is_number(e))
                bad = 1;
            else
                m->world.m[k] = json_number_value(e);
        }
        if (!bad && vv_transform_check(&m->world) != VV_OK)
            bad = 1;
        m->world.known = 1;
    }
    if (bad || m->format_version < VV_STORE_FORMAT_MIN ||
        m->format_version > VV_STORE_FORMAT_VERSION) {
        json_decref(root);
        return vv_error_set(err, VV_EFORMAT, 0, "meta record is missing fields or has format %d",
                            m->format_version);
    }
    vv_store_meta_layout(m);
    json_t *chs = json_object_get(root, "channels");
    size_t i;
    json_t *o;
    json_array_foreach(chs, i, o)
    {
        char name[32], t[16];
        if (get_str(o, "name", name, sizeof name) || vv_channel_parse(name) < 0) {
            bad = 1;
            break;
        }
        vv_channel_info *ci = &m->ch[vv_channel_parse(name)];
        ci->present = 1;
        bad |= get_str(o, "type", t, sizeof t);
        ci->type = vv_type_parse(t);
        bad |= get_str(o, "source_type", t, sizeof t);
        ci->source_type = vv_type_parse(t);
        ci->value_type = get_str(o, "value_type", t, sizeof t) == 0 ? vv_type_parse(t)
                                                                    : ci->source_type;
        bad |= get_int(o, "levels", 1, m->levels, &v);
        ci->levels = (int)v;
        ci->scale = json_number_value(json_object_get(o, "scale"));
        ci->offset = json_number_value(json_object_get(o, "offset"));
        bad |= get_int(o, "min", 0, UINT32_MAX, &v);
        ci->vmin = (uint32_t)v;
        bad |= get_int(o, "max", 0, UINT32_MAX, &v);
        ci->vmax = (uint32_t)v;
        ci->gradient_max = json_number_value(json_object_get(o, "gradient_max"));
        get_str(o, "source", ci->source, sizeof ci->source);
        if (ci->type != VV_TYPE_U8 && ci->type != VV_TYPE_U16 && ci->type != VV_TYPE_U32)
            bad = 1;
        json_t *lv = json_object_get(o, "level_stats");
        size_t l;
        json_t *e;
        json_array_foreach(lv, l, e)
        {
            if (l >= (size_t)ci->levels)
                break;
            vv_level_info *li = &ci->level[l];
            li->stored = (uint64_t)json_integer_value(json_object_get(e, "stored"));
            li->uniform = (uint64_t)json_integer_value(json_object_get(e, "uniform"));
            li->absent = (uint64_t)json_integer_value(json_object_get(e, "absent"));
            li->raw_bytes = (uint64_t)json_integer_value(json_object_get(e, "raw_bytes"));
            li->db_bytes = (uint64_t)json_integer_value(json_object_get(e, "db_bytes"));
        }
    }
    json_t *labels = json_object_get(root, "labels");
    if (!bad && json_is_array(labels) && json_array_size(labels) > 0) {
        m->labels = calloc(json_array_size(labels), sizeof *m->labels);
        if (m->labels == NULL)
            bad = 1;
        json_array_foreach(labels, i, o)
        {
            if (bad)
                break;
            vv_label *lb = &m->labels[m->label_count++];
            if (get_int(o, "id", 0, UINT32_MAX, &v))
                bad = 1;
            lb->id = (uint32_t)v;
            get_str(o, "name", lb->name, sizeof lb->name);
            json_t *rgb = json_object_get(o, "rgb");
            if (json_is_array(rgb) && json_array_size(rgb) == 3) {
                lb->has_rgb = 1;
                for (size_t k = 0; k < 3; k++)
                    lb->rgb[k] = (uint8_t)json_integer_value(json_array_get(rgb, k));
            }
        }
    }
    json_decref(root);
    if (bad) {
        vv_store_meta_free(m);
        return vv_error_set(err, VV_EFORMAT, 0, "meta record has a bad channel or label entry");
    }
    return VV_OK;
}
