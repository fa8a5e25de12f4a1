/* Error table and error records. */
#include "vv_common.h"

#include <stdio.h>
#include <string.h>

const char *vv_strerror(int code)
{
    switch (code) {
#define VV__ERR_TEXT(name, val, text)                                                          \
    case (val):                                                                                \
        return text;
        VV_ERRNO_MAP(VV__ERR_TEXT)
#undef VV__ERR_TEXT
    }
    return "unknown error";
}

const char *vv_errname(int code)
{
    switch (code) {
#define VV__ERR_NAME(name, val, text)                                                          \
    case (val):                                                                                \
        return "VV_" #name;
        VV_ERRNO_MAP(VV__ERR_NAME)
#undef VV__ERR_NAME
    }
    return "VV_UNKNOWN";
}

int vv_error_set(vv_error *err, int code, int sys, const char *fmt, ...)
{
    if (err == NULL || err->code != VV_OK)
        return code;
    err->code = code;
    err->sys = sys;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
    return code;
}

void vv_error_prefix(vv_error *err, const char *fmt, ...)
{
    if (err == NULL || err->code == VV_OK)
        return;
    char head[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(head, sizeof head, fmt, ap);
    va_end(ap);
    /* Assembled by hand: the result is truncated to the record's size on purpose. */
    char tmp[sizeof err->msg];
    size_t cap = sizeof tmp - 1, n = 0;
    const char *parts[3] = {head, ": ", err->msg};
    for (int i = 0; i < 3; i++) {
        size_t l = strlen(parts[i]);
        if (l > cap - n)
            l = cap - n;
        memcpy(tmp + n, parts[i], l);
        n += l;
    }
    tmp[n] = '\0';
    memcpy(err->msg, tmp, n + 1);
}

void vv_error_clear(vv_error *err)
{
    if (err == NULL)
        return;
    err->code = VV_OK;
    err->sys = 0;
    err->msg[0] = '\0';
}
