/* Calls into MuJoCo that turn an mju_error into an error code instead of an exit.
 *
 * MuJoCo (3.3 to 3.9 at least) reports a fatal error through mju_error_raw, which calls
 * the thread-local handler set with _mjPRIVATE__set_tls_error_fn, else the global
 * mju_user_error, else writes MUJOCO_LOG.TXT and calls exit(1). The handler must not
 * return. The Python bindings set their own thread-local handler around each call they
 * make (it longjmps back into their C++ wrapper, which throws mujoco.FatalError) and
 * clear it afterwards, so a native call made from Rust would otherwise exit the process.
 *
 * Each prigo_mj_* function below installs a handler that longjmps back to a setjmp in
 * the same function, makes one MuJoCo call, and restores the handler it found (so it
 * nests inside a caller that set its own). The only frames a longjmp ever crosses are
 * MuJoCo's C frames and this file's, never a Rust frame. It returns 0, or 1 with
 * MuJoCo's message in prigo_mj_error_message() (thread-local, valid until the next
 * error on this thread).
 *
 * No MuJoCo header is needed: the few prototypes are declared here, and the functions
 * themselves are resolved at run time by the caller (they come from the libmujoco that
 * the Python package loaded). No automatic variable is modified between setjmp and a
 * possible longjmp, so none needs to be volatile.
 */
#include <setjmp.h>
#include <string.h>

typedef void (*prigo_msg_fn)(const char*);

/* The two private entry points of libmujoco that manage the thread-local handler. */
typedef struct {
  void (*set_tls_error_fn)(prigo_msg_fn);
  prigo_msg_fn (*get_tls_error_fn)(void);
} prigo_mj_errors;

typedef void (*prigo_step_fn)(const void* m, void* d);
typedef void (*prigo_jac_site_fn)(const void* m, const void* d, double* jacp, double* jacr, int site);
typedef void (*prigo_full_m_fn)(const void* m, double* dst, const double* M);

#if defined(_MSC_VER)
#define PRIGO_TLS __declspec(thread)
#else
#define PRIGO_TLS _Thread_local
#endif

/* _setjmp/_longjmp do not save and restore the signal mask (a system call on some
 * platforms); MuJoCo does not change it. Windows has only setjmp/longjmp. */
#if defined(_WIN32)
#define PRIGO_SETJMP(env) setjmp(env)
#define PRIGO_LONGJMP(env) longjmp(env, 1)
#else
#define PRIGO_SETJMP(env) _setjmp(env)
#define PRIGO_LONGJMP(env) _longjmp(env, 1)
#endif

static PRIGO_TLS jmp_buf* prigo_target;  /* the innermost guarded call on this thread */
static PRIGO_TLS char prigo_message[1024];

static void prigo_on_error(const char* msg) {
  strncpy(prigo_message, msg ? msg : "(no message)", sizeof prigo_message - 1);
  prigo_message[sizeof prigo_message - 1] = '\0';
  PRIGO_LONGJMP(*prigo_target);
}

/* Runs CALL with the handler installed; sets rc to 0, or 1 after an mju_error. */
#define PRIGO_GUARDED(api, CALL)                       \
  int rc;                                              \
  jmp_buf env;                                         \
  jmp_buf* outer = prigo_target;                       \
  prigo_msg_fn previous = (api)->get_tls_error_fn();   \
  prigo_target = &env;                                 \
  (api)->set_tls_error_fn(prigo_on_error);             \
  if (PRIGO_SETJMP(env) == 0) {                        \
    CALL;                                              \
    rc = 0;                                            \
  } else {                                             \
    rc = 1;                                            \
  }                                                    \
  (api)->set_tls_error_fn(previous);                   \
  prigo_target = outer;                                \
  return rc

int prigo_mj_step(const prigo_mj_errors* api, prigo_step_fn f, const void* m, void* d) {
  PRIGO_GUARDED(api, f(m, d));
}

int prigo_mj_jac_site(const prigo_mj_errors* api, prigo_jac_site_fn f, const void* m, const void* d, double* jacp,
                      double* jacr, int site) {
  PRIGO_GUARDED(api, f(m, d, jacp, jacr, site));
}

int prigo_mj_full_m(const prigo_mj_errors* api, prigo_full_m_fn f, const void* m, double* dst, const double* M) {
  PRIGO_GUARDED(api, f(m, dst, M));
}

const char* prigo_mj_error_message(void) { return prigo_message; }
