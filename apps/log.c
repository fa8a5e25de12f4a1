/* Logging to stderr for the volvault program: "PROGRAM: message" lines. */
#include "cli.h"

#include <stdarg.h>
#include <stdio.h>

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
