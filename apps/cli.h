/* Shared by the volvault subcommands: option scanning and the command table. */
#ifndef VV_APPS_CLI_H
#define VV_APPS_CLI_H

#include <stdint.h>

#include "vv_store.h"

/* Logging to stderr (apps/log.c; the library never prints): a program-wide prefix
 * ("volvault") and a verbosity level. */
void vv_log_set_program(const char *name);
void vv_log_set_verbose(int level);
int vv_log_verbose(void);
void vv_log_info(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
void vv_log_debug(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
/* Prints "PROGRAM: message" as one line on stderr. */
void vv_log_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

typedef struct vv_cmd {
    const char *name;
    const char *summary;
    const char *usage; /* full help text */
    int (*run)(int argc, char **argv);
} vv_cmd;

/* Option scanner over argv[1..]: `--name value`, `--name=value` and flags. */
typedef struct vv_args {
    int argc;
    char **argv;
    int i;
    const char *cmd;
    const char *value; /* value of the last matched option */
    int bad;           /* an error line was printed */
} vv_args;

void vv_args_init(vv_args *a, int argc, char **argv, const char *cmd);
/* Next argument or NULL at the end. */
const char *vv_args_next(vv_args *a);
/* Is arg the option name? For options with values, fetches the value into a->value. */
int vv_args_flag(vv_args *a, const char *arg, const char *name);
int vv_args_opt(vv_args *a, const char *arg, const char *name);
/* Prints "volvault CMD: message" and sets a->bad. Returns 2. */
int vv_args_fail(vv_args *a, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* The last branch of an option loop: an unknown option is refused, the first other argument
 * is the store, a second one is refused. */
void vv_args_other(vv_args *a, const char *arg, const char **store);
/* Value parsers that report bad values by option name. */
int vv_args_u64(vv_args *a, const char *name, uint64_t lo, uint64_t hi, uint64_t *out);
int vv_args_size(vv_args *a, const char *name, uint64_t *out);

/* Opens a store read-only and refuses an incomplete one; prints the error. 0 on success. */
int vv_cli_open_store(const char *path, vv_store **s);

int vv_cmd_ingest(int argc, char **argv);
int vv_cmd_info(int argc, char **argv);
int vv_cmd_extract(int argc, char **argv);
int vv_cmd_export(int argc, char **argv);
int vv_cmd_phantom(int argc, char **argv);
int vv_cmd_render(int argc, char **argv);
int vv_cmd_stats(int argc, char **argv);
int vv_cmd_slice(int argc, char **argv);
int vv_cmd_verify(int argc, char **argv);
int vv_cmd_histogram(int argc, char **argv);
int vv_cmd_parc_calibrate(int argc, char **argv);
int vv_cmd_lightfield(int argc, char **argv);
int vv_cmd_world(int argc, char **argv);
int vv_cmd_serve(int argc, char **argv);
int vv_cmd_mesh(int argc, char **argv);
int vv_cmd_measure(int argc, char **argv);
int vv_cmd_animate(int argc, char **argv);

/* A label list for --label: "all" (*ids = NULL), ids, names of the label table and ranges
 * A-B, comma separated; sorted, without repeats. Prints the error; 0 on success. */
int vv_cli_label_set(const char *cmd, const vv_store_meta *m, const char *spec, uint32_t **ids,
                     size_t *n);

extern const char vv_usage_ingest[], vv_usage_info[], vv_usage_extract[], vv_usage_export[], vv_usage_phantom[],
    vv_usage_render[], vv_usage_stats[], vv_usage_histogram[],
    vv_usage_slice[], vv_usage_verify[], vv_usage_parc[],
    vv_usage_lightfield[], vv_usage_world[], vv_usage_serve[], vv_usage_mesh[],
    vv_usage_measure[], vv_usage_animate[];

#endif
