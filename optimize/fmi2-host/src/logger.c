/* The FMI 2.0 host logger: fmi2CallbackLogger is variadic (printf-style), which
 * stable Rust cannot define. This shim formats the message with vsnprintf and
 * forwards it to a non-variadic sink whose pointer is the first field of the
 * componentEnvironment the host passed to fmi2Instantiate. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void (*fmi2_host_sink)(void *env, const char *instance_name, int status,
                               const char *category, const char *message);

/* Must match `LoggerEnvHeader` in src/logger.rs. */
typedef struct {
    fmi2_host_sink sink;
} fmi2_host_env;

void fmi2_host_logger(void *env, const char *instance_name, int status,
                      const char *category, const char *message, ...) {
    char stack_buf[1024];
    char *buf = stack_buf;
    char *heap = NULL;
    va_list ap;
    int n;

    if (message == NULL) {
        message = "";
    }
    va_start(ap, message);
    n = vsnprintf(stack_buf, sizeof stack_buf, message, ap);
    va_end(ap);
    if (n < 0) {
        buf = "(fmi2-host: the FMU sent a message that vsnprintf could not format)";
    } else if ((size_t)n >= sizeof stack_buf) {
        heap = (char *)malloc((size_t)n + 1);
        if (heap != NULL) {
            va_start(ap, message);
            vsnprintf(heap, (size_t)n + 1, message, ap);
            va_end(ap);
            buf = heap;
        }
        /* else: keep the truncated stack copy */
    }
    if (env != NULL && ((fmi2_host_env *)env)->sink != NULL) {
        ((fmi2_host_env *)env)->sink(env, instance_name, status, category, buf);
    } else {
        fprintf(stderr, "[%s] %s: %s\n", instance_name ? instance_name : "?",
                category ? category : "?", buf);
    }
    free(heap);
}
