/* Error table, error records and logging. */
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

static const char *log_program = "volvault";
static int log_verbose_level;

void vv_log_set_program(const char *name)
{
    log_program = name;
}

void vv_log_set_verbose(int level)
{
    log_verbose_level = level;
}

int vv_log_verbose(void)
{
    return log_verbose_level;
}

static void log_line(const char *fmt, va_list ap)
{
    char line[1024];
    vsnprintf(line, sizeof line, fmt, ap);
    fprintf(stderr, "%s: %s\n", log_program, line);
}

void vv_log_info(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    log_line(fmt, ap);
    va_end(ap);
}

void vv_log_debug(const char *fmt, ...)
{
    if (log_verbose_level <= 0)
        return;
    va_list ap;
    va_start(ap, fmt);
    log_line(fmt, ap);
    va_end(ap);
}

void vv_log_error(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    log_line(fmt, ap);
    va_end(ap);
}
