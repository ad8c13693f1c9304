"""C text of the repairs that :mod:`plant_models.export` applies to CasADi's FMI wrapper.

Kept apart from the export logic so the C reads as C.  ``@MODEL@`` stands for the
model identifier.  The memory struct gains the fields below; ``pm_vr_kind``,
``pm_start_vr``, ``PM_TOKEN`` and the CoSimulation tolerances ``PM_CS_RTOL`` and
``PM_CS_ATOL`` are generated per model by the export.
"""

INCLUDES = """\
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
"""

MEMORY_FIELDS = """\
  // plant_models.export: 1 after fmi3ExitInitializationMode, 0 before
  int initialized;
  // plant_models.export: logger of the importer
  fmi3InstanceEnvironment instance_environment;
  fmi3LogMessageCallback log_message;
  // plant_models.export: CoSimulation (fmi3DoStep's embedded integrator)
  int cosim;  // 1: instantiated for CoSimulation
  double cs_h;  // last accepted internal step, s (0: none yet)
  unsigned long long cs_evaluations;  // right-hand sides evaluated by fmi3DoStep so far
  double cs_k[7][N_X + 1];  // Dormand-Prince stage derivatives
  double cs_x1[N_X + 1];  // candidate state of a step
  double cs_xs[N_X + 1];  // stage state
"""

HELPERS = r"""
/* ---- plant_models.export: helpers ---- */
#define PM_TIME_VR ((fmi3ValueReference)4294967295u)
#define PM_NONE 0
#define PM_SETTABLE 1
#define PM_BEFORE_INIT 2
#define PM_READ_ONLY 3

static void pm_log(casadi_fmi_memory* m, const char* fmt, ...) {
  char buf[512];
  va_list ap;
  if (!m || !m->log_message) return;
  va_start(ap, fmt);
  vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  m->log_message(m->instance_environment, fmi3Error, "logStatusError", buf);
}

/* Number of elements of model variable vr; 0 if vr is not one (time included). */
static size_t pm_size(fmi3ValueReference vr) {
  if (vr >= N_VAR || pm_vr_kind[vr] == PM_NONE) return 0;
  return var_offset[vr + 1] - var_offset[vr];
}

/* Check value references for a derivative call; add up their sizes. */
static int pm_check_vrs(casadi_fmi_memory* m, const char* fn,
    const fmi3ValueReference vrs[], size_t n, size_t* total) {
  size_t i, sz;
  if (n > 0 && !vrs) {
    pm_log(m, "%s: null value reference array", fn);
    return 1;
  }
  for (i = 0; i < n; ++i) {
    sz = pm_size(vrs[i]);
    if (sz == 0) {
      pm_log(m, "%s: %u is not a value reference of a model variable", fn, (unsigned)vrs[i]);
      return 1;
    }
    *total += sz;
  }
  return 0;
}

/* FMU state: everything that defines the instance between two calls. */
#define PM_STATE_TAG 0x504d5331u
typedef struct {
  unsigned int tag;
  unsigned int n_mem;
  unsigned int n_zero;
  int initialized;
  int continuous_states_changed;
  int zeroind;
  char token[40];
  double t;
  double cs_h;
  double v[SZ_MEM];
  int triggerable[N_ZERO + 1];
} pm_fmu_state;

static void pm_save(const casadi_fmi_memory* m, pm_fmu_state* s) {
  size_t i;
  memset(s, 0, sizeof *s);
  s->tag = PM_STATE_TAG;
  s->n_mem = SZ_MEM;
  s->n_zero = N_ZERO;
  s->initialized = m->initialized;
  s->continuous_states_changed = m->continuous_states_changed;
  s->zeroind = m->zeroind;
  strncpy(s->token, PM_TOKEN, sizeof s->token - 1);
  s->t = m->t;
  s->cs_h = m->cs_h;
  for (i = 0; i < SZ_MEM; ++i) s->v[i] = m->v[i];
  for (i = 0; i < N_ZERO; ++i) s->triggerable[i] = m->triggerable[i];
}

static int pm_valid_state(const pm_fmu_state* s) {
  return s->tag == PM_STATE_TAG && s->n_mem == SZ_MEM && s->n_zero == N_ZERO
      && strncmp(s->token, PM_TOKEN, sizeof s->token) == 0;
}

static void pm_restore(casadi_fmi_memory* m, const pm_fmu_state* s) {
  size_t i;
  m->initialized = s->initialized;
  m->continuous_states_changed = s->continuous_states_changed;
  m->zeroind = s->zeroind;
  m->t = s->t;
  m->cs_h = s->cs_h;
  for (i = 0; i < SZ_MEM; ++i) m->v[i] = s->v[i];
  for (i = 0; i < SZ_MEM; ++i) m->d[i] = 0;
  for (i = 0; i < N_ZERO; ++i) m->triggerable[i] = s->triggerable[i];
  // The evaluation buffers belong to the old point: evaluate again before use
  m->up_to_date = 0;
}

/* ---- plant_models.export: the CoSimulation step ----
   fmi3DoStep integrates the model's own CasADi-generated right-hand side (the
   function the Model Exchange interface evaluates) with the inputs held, by the
   Dormand-Prince 5(4) embedded Runge-Kutta pair with error control (local
   extrapolation, first-same-as-last, the step size carried from one
   communication step to the next). */
/* PM_CS_RTOL and PM_CS_ATOL, its tolerances, are generated with the tables. */
#define PM_CS_MAX_STEPS 100000

/* xdot = f(t, x, u, p) with u and p already in m->u and m->p; 0 on success. */
static int pm_rhs(casadi_fmi_memory* m, double t, const double* x, double* xdot) {
  size_t i;
  int mem, flag;
  double tt = t;
  i = 0;
  m->arg[i++] = &tt;
  m->arg[i++] = x;
  m->arg[i++] = m->z;
  m->arg[i++] = m->p;
  m->arg[i++] = m->u;
  i = 0;
  m->res[i++] = xdot;
  m->res[i++] = 0;
  m->res[i++] = 0;
  m->res[i++] = 0;
  mem = @MODEL@_checkout();
  flag = @MODEL@(m->arg, m->res, m->iw, m->w, mem);
  @MODEL@_release(mem);
  ++m->cs_evaluations;
  if (flag) return flag;
  for (i = 0; i < N_X; ++i) {
    if (xdot[i] != xdot[i] || xdot[i] - xdot[i] != 0) return 1;  /* NaN or infinite */
  }
  return 0;
}

/* Right-hand sides that fmi3DoStep of this instance has evaluated (not an FMI function:
   benchmarks count the cost of a step with it, free of machine load). */
FMI3_Export unsigned long long pm_rhs_evaluations(fmi3Instance instance) {
  return instance ? ((casadi_fmi_memory*)instance)->cs_evaluations : 0;
}

/* Integrate the states in m->v from t0 over h; 0 on success, else the states are
   left as they were and *why says what failed. */
static int pm_integrate(casadi_fmi_memory* m, double t0, double h, const char** why) {
  static const double c2 = 1.0 / 5, c3 = 3.0 / 10, c4 = 4.0 / 5, c5 = 8.0 / 9;
  static const double a21 = 1.0 / 5;
  static const double a31 = 3.0 / 40, a32 = 9.0 / 40;
  static const double a41 = 44.0 / 45, a42 = -56.0 / 15, a43 = 32.0 / 9;
  static const double a51 = 19372.0 / 6561, a52 = -25360.0 / 2187, a53 = 64448.0 / 6561,
                      a54 = -212.0 / 729;
  static const double a61 = 9017.0 / 3168, a62 = -355.0 / 33, a63 = 46732.0 / 5247,
                      a64 = 49.0 / 176, a65 = -5103.0 / 18656;
  static const double b1 = 35.0 / 384, b3 = 500.0 / 1113, b4 = 125.0 / 192,
                      b5 = -2187.0 / 6784, b6 = 11.0 / 84;
  /* b - b_hat: the error estimate of the embedded fourth-order solution */
  static const double e1 = 71.0 / 57600, e3 = -71.0 / 16695, e4 = 71.0 / 1920,
                      e5 = -17253.0 / 339200, e6 = 22.0 / 525, e7 = -1.0 / 40;
  double x[N_X + 1];
  double (*k)[N_X + 1] = m->cs_k;
  double *x1 = m->cs_x1, *xs = m->cs_xs;
  double t = t0, t_end = t0 + h, dt, err, sc, d, fac, done_h = m->cs_h;
  size_t i;
  long steps = 0;
  int last;
  for (i = 0; i < N_P; ++i) m->p[i] = m->v[p_vr[i]];
  for (i = 0; i < N_U; ++i) m->u[i] = m->v[u_vr[i]];
  for (i = 0; i < N_X; ++i) x[i] = m->v[x_vr[i]];
  if (N_X == 0) return 0;
  if (pm_rhs(m, t, x, k[0])) {
    *why = "the right-hand side is not finite at the start of the step";
    return 1;
  }
  dt = m->cs_h > 0 ? m->cs_h : h / 8;
  for (;;) {
    if (++steps > PM_CS_MAX_STEPS) {
      *why = "more than 100000 internal steps in one communication step";
      return 1;
    }
    last = 0;
    if (dt >= t_end - t) {
      dt = t_end - t;
      last = 1;
    }
    if (dt <= 1e-14 * (1.0 + (t < 0 ? -t : t))) {
      *why = "the internal step fell below 1e-14 s";
      return 1;
    }
    for (i = 0; i < N_X; ++i) xs[i] = x[i] + dt * a21 * k[0][i];
    if (pm_rhs(m, t + c2 * dt, xs, k[1])) goto reject_nonfinite;
    for (i = 0; i < N_X; ++i) xs[i] = x[i] + dt * (a31 * k[0][i] + a32 * k[1][i]);
    if (pm_rhs(m, t + c3 * dt, xs, k[2])) goto reject_nonfinite;
    for (i = 0; i < N_X; ++i)
      xs[i] = x[i] + dt * (a41 * k[0][i] + a42 * k[1][i] + a43 * k[2][i]);
    if (pm_rhs(m, t + c4 * dt, xs, k[3])) goto reject_nonfinite;
    for (i = 0; i < N_X; ++i)
      xs[i] = x[i] + dt * (a51 * k[0][i] + a52 * k[1][i] + a53 * k[2][i] + a54 * k[3][i]);
    if (pm_rhs(m, t + c5 * dt, xs, k[4])) goto reject_nonfinite;
    for (i = 0; i < N_X; ++i)
      xs[i] = x[i] + dt * (a61 * k[0][i] + a62 * k[1][i] + a63 * k[2][i] + a64 * k[3][i]
                           + a65 * k[4][i]);
    if (pm_rhs(m, t + dt, xs, k[5])) goto reject_nonfinite;
    for (i = 0; i < N_X; ++i)
      x1[i] = x[i] + dt * (b1 * k[0][i] + b3 * k[2][i] + b4 * k[3][i] + b5 * k[4][i]
                           + b6 * k[5][i]);
    if (pm_rhs(m, t + dt, x1, k[6])) goto reject_nonfinite;
    err = 0;
    for (i = 0; i < N_X; ++i) {
      d = dt * (e1 * k[0][i] + e3 * k[2][i] + e4 * k[3][i] + e5 * k[4][i] + e6 * k[5][i]
                + e7 * k[6][i]);
      sc = PM_CS_ATOL + PM_CS_RTOL * (fabs(x[i]) > fabs(x1[i]) ? fabs(x[i]) : fabs(x1[i]));
      err += (d / sc) * (d / sc);
    }
    err = sqrt(err / N_X);
    if (!(err == err)) goto reject_nonfinite;
    /* Step-size factor: 0.9 err^(-1/5), kept within [0.2, 5] */
    fac = err > 0 ? 0.9 * pow(err, -0.2) : 5.0;
    if (fac > 5.0) fac = 5.0;
    if (fac < 0.2) fac = 0.2;
    if (err <= 1.0) {
      t = last ? t_end : t + dt;
      for (i = 0; i < N_X; ++i) {
        x[i] = x1[i];
        k[0][i] = k[6][i];  /* first same as last */
      }
      /* the clipped last step says nothing about the step size the solution allows */
      if (!last || done_h <= 0) done_h = dt * fac;
      if (last) break;
      dt *= fac;
    } else {
      dt *= fac;  /* err > 1: fac < 0.9 */
    }
    continue;
  reject_nonfinite:
    dt *= 0.2;
  }
  for (i = 0; i < N_X; ++i) m->v[x_vr[i]] = x[i];
  m->cs_h = done_h;
  return 0;
}
/* ---- end plant_models.export helpers ---- */
"""

_RESET = """\
FMI3_Export fmi3Status fmi3Reset(fmi3Instance instance) {
  // Local variables
  size_t i;
  casadi_fmi_memory* m;
  // Cast to memory struct
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  // Initialize variables
  for (i = 0; i < SZ_MEM; ++i) m->v[i] = start[i];
  // Reset derivative buffer
  for (i = 0; i < SZ_MEM; ++i) m->d[i] = 0;
  m->t = 0;
  // No internal step of the CoSimulation integrator yet
  m->cs_h = 0;
  // Not evaluated
  m->up_to_date = 0;
  // Zero index is negative: No event
  m->zeroind = -1;
  m->continuous_states_changed = 0;
  // Back to Instantiated Mode
  m->initialized = 0;
  // Do not permit events to be triggered unless they have been strictly positive
  for (i = 0; i < N_ZERO; ++i) m->triggerable[i] = 0;
  return fmi3OK;
}
"""

_INSTANTIATE = """\
/* One instance for either interface (cosim: 0 Model Exchange, 1 CoSimulation) */
static fmi3Instance pm_instantiate(const char* fn, int cosim,
    fmi3String instanceName,
    fmi3String instantiationToken,
    fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage) {
  // Local variables
  casadi_fmi_memory* m;
  char* name;
  char msg[160];
  size_t len;
  // The token must be the one of the modelDescription.xml this binary was built with
  if (!instantiationToken || strcmp(instantiationToken, PM_TOKEN) != 0) {
    snprintf(msg, sizeof msg, "%s: instantiationToken does not match this binary", fn);
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", msg);
    return 0;
  }
  // Allocate memory structure and a copy of the instance name
  m = (casadi_fmi_memory*)calloc(1, sizeof(casadi_fmi_memory));
  if (!instanceName) instanceName = "";
  len = strlen(instanceName);
  name = (char*)malloc(len + 1);
  if (!m || !name) {
    free(m);
    free(name);
    return 0;
  }
  memcpy(name, instanceName, len + 1);
  // Increase counters for codegen
  @MODEL@_incref();
#if N_ZERO > 0
  transition_@MODEL@_incref();
#endif  // N_ZERO > 0
  // Copy meta data
  m->instance_name = name;
  m->instance_environment = instanceEnvironment;
  m->log_message = logMessage;
  m->cosim = cosim;
  // Call reset function (return flag does not need to be checked)
  (void)fmi3Reset(m);
  // Return pointer to instance
  return m;
}
FMI3_Export fmi3Instance fmi3InstantiateModelExchange(
    fmi3String instanceName,
    fmi3String instantiationToken,
    fmi3String resourcePath,
    fmi3Boolean visible,
    fmi3Boolean loggingOn,
    fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage) {
  (void)resourcePath;  // unused
  (void)visible;  // unused
  (void)loggingOn;  // unused: errors are always logged
  return pm_instantiate("fmi3InstantiateModelExchange", 0, instanceName, instantiationToken,
    instanceEnvironment, logMessage);
}
"""

_INSTANTIATE_CS = """\
FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName,
    fmi3String instantiationToken,
    fmi3String resourcePath,
    fmi3Boolean visible,
    fmi3Boolean loggingOn,
    fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
  (void)resourcePath;  // unused
  (void)visible;  // unused
  (void)loggingOn;  // unused: errors are always logged
  (void)earlyReturnAllowed;  // a step never returns early
  (void)requiredIntermediateVariables;  // no intermediate updates
  (void)nRequiredIntermediateVariables;  // unused
  (void)intermediateUpdate;  // unused
  if (eventModeUsed) {
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
      "fmi3InstantiateCoSimulation: this FMU has no event mode (hasEventMode=false)");
    return 0;
  }
  return pm_instantiate("fmi3InstantiateCoSimulation", 1, instanceName, instantiationToken,
    instanceEnvironment, logMessage);
}
"""

_DO_STEP = """\
FMI3_Export fmi3Status fmi3DoStep(fmi3Instance instance,
    fmi3Float64 currentCommunicationPoint,
    fmi3Float64 communicationStepSize,
    fmi3Boolean noSetFMUStatePriorToCurrentPoint,
    fmi3Boolean* eventHandlingNeeded,
    fmi3Boolean* terminateSimulation,
    fmi3Boolean* earlyReturn,
    fmi3Float64* lastSuccessfulTime) {
  casadi_fmi_memory* m;
  const char* why = "";
  double t0 = currentCommunicationPoint, h = communicationStepSize;
  (void)noSetFMUStatePriorToCurrentPoint;  // unused: states are kept either way
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
  if (terminateSimulation) *terminateSimulation = fmi3False;
  if (earlyReturn) *earlyReturn = fmi3False;
  if (lastSuccessfulTime) *lastSuccessfulTime = m->t;
  if (!m->cosim) {
    pm_log(m, "fmi3DoStep: the instance was created for Model Exchange");
    return fmi3Error;
  }
  if (!m->initialized) {
    pm_log(m, "fmi3DoStep: call fmi3ExitInitializationMode first");
    return fmi3Error;
  }
  if (!(h > 0) || h - h != 0) {
    pm_log(m, "fmi3DoStep: communicationStepSize must be > 0 and finite, got %g", h);
    return fmi3Error;
  }
  if (!(fabs(t0 - m->t) <= 1e-9 * (1.0 + fabs(m->t)))) {
    pm_log(m, "fmi3DoStep: currentCommunicationPoint %.17g differs from the FMU's time %.17g",
      t0, m->t);
    return fmi3Error;
  }
  if (pm_integrate(m, m->t, h, &why)) {
    pm_log(m, "fmi3DoStep: integration from t = %.17g s over %g s failed: %s", m->t, h, why);
    // Outputs stay those of the last communication point
    m->up_to_date = 0;
    return fmi3Error;
  }
  m->t = t0 + h;
  m->up_to_date = 0;
  if (lastSuccessfulTime) *lastSuccessfulTime = m->t;
  return fmi3OK;
}
"""

_FREE_INSTANCE = """\
FMI3_Export void fmi3FreeInstance(fmi3Instance instance) {
  casadi_fmi_memory* m;
  m = (casadi_fmi_memory*)instance;
  if (m) {
    free((void*)m->instance_name);
    // Free memory structure
    free(m);
    // Decrease counters for codegen
    @MODEL@_decref();
#if N_ZERO > 0
    transition_@MODEL@_decref();
#endif  // N_ZERO > 0
  }
}
"""

_SET_FLOAT64 = """\
FMI3_Export fmi3Status fmi3SetFloat64(
    fmi3Instance instance,
    const fmi3ValueReference valueReferences[],
    size_t nValueReferences,
    const fmi3Float64 values[],
    size_t nValues) {
  // Local variables
  casadi_fmi_memory* m;
  size_t i, j, k, sz, total, val_ind;
  fmi3ValueReference vr;
  // Cast to memory struct
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (nValueReferences > 0 && (!valueReferences || !values)) {
    pm_log(m, "fmi3SetFloat64: null array");
    return fmi3Error;
  }
  // Check every value reference before changing anything
  total = 0;
  for (i = 0; i < nValueReferences; ++i) {
    vr = valueReferences[i];
    if (vr == PM_TIME_VR) {
      pm_log(m, "fmi3SetFloat64: time (%u) cannot be set; use fmi3SetTime", (unsigned)vr);
      return fmi3Error;
    }
    sz = pm_size(vr);
    if (sz == 0) {
      pm_log(m, "fmi3SetFloat64: %u is not a value reference of a model variable", (unsigned)vr);
      return fmi3Error;
    }
    if (pm_vr_kind[vr] == PM_READ_ONLY) {
      pm_log(m, "fmi3SetFloat64: variable %u is calculated and cannot be set", (unsigned)vr);
      return fmi3Error;
    }
    if (pm_vr_kind[vr] == PM_BEFORE_INIT && m->initialized) {
      pm_log(m, "fmi3SetFloat64: fixed parameter %u cannot be set after initialization",
        (unsigned)vr);
      return fmi3Error;
    }
    total += sz;
  }
  if (total != nValues) {
    pm_log(m, "fmi3SetFloat64: %u values for %u elements", (unsigned)nValues, (unsigned)total);
    return fmi3Error;
  }
  // Not evaluated
  m->up_to_date = 0;
  // Copy elements
  val_ind = 0;
  for (i = 0; i < nValueReferences; ++i) {
    vr = valueReferences[i];
    sz = pm_size(vr);
    for (j = 0; j < sz; ++j) m->v[var_offset[vr] + j] = values[val_ind++];
    // Before initialization a start parameter also sets its state
    if (!m->initialized) {
      for (k = 0; k < N_X; ++k) {
        if (pm_start_vr[k] == vr) m->v[var_offset[x_vr[k]]] = m->v[var_offset[vr]];
      }
    }
  }
  return fmi3OK;
}
"""

_GET_FLOAT64 = """\
FMI3_Export fmi3Status fmi3GetFloat64(
    fmi3Instance instance,
    const fmi3ValueReference valueReferences[],
    size_t nValueReferences,
    fmi3Float64 values[],
    size_t nValues) {
  // Local variables
  casadi_fmi_memory* m;
  size_t i, j, sz, total, val_ind;
  fmi3ValueReference vr;
  // Cast to memory struct
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (nValueReferences > 0 && (!valueReferences || !values)) {
    pm_log(m, "fmi3GetFloat64: null array");
    return fmi3Error;
  }
  // Check every value reference before writing anything
  total = 0;
  for (i = 0; i < nValueReferences; ++i) {
    vr = valueReferences[i];
    sz = vr == PM_TIME_VR ? 1 : pm_size(vr);
    if (sz == 0) {
      pm_log(m, "fmi3GetFloat64: %u is not a value reference of a model variable", (unsigned)vr);
      return fmi3Error;
    }
    total += sz;
  }
  if (total != nValues) {
    pm_log(m, "fmi3GetFloat64: %u values for %u elements", (unsigned)nValues, (unsigned)total);
    return fmi3Error;
  }
  // Evaluate, if necessary
  if (!m->up_to_date) {
    // Evaluate state derivatives and outputs
    if (evaluate(m)) {
      pm_log(m, "fmi3GetFloat64: evaluation failed");
      return fmi3Error;
    }
    // Now evaluated
    m->up_to_date = 1;
  }
  // Copy elements
  val_ind = 0;
  for (i = 0; i < nValueReferences; ++i) {
    vr = valueReferences[i];
    if (vr == PM_TIME_VR) {
      values[val_ind++] = m->t;
      continue;
    }
    sz = pm_size(vr);
    for (j = 0; j < sz; ++j) values[val_ind++] = m->v[var_offset[vr] + j];
  }
  return fmi3OK;
}
"""

_EXIT_INIT = """\
FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
  casadi_fmi_memory* m;
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  // Start parameters no longer set the states; fixed parameters are frozen
  m->initialized = 1;
  return fmi3OK;
}
"""

_SET_TIME = """\
FMI3_Export fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
  casadi_fmi_memory* m;
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  m->t = time;
  // The right-hand side may depend on time
  m->up_to_date = 0;
  return fmi3OK;
}
"""

_COMPLETED_INTEGRATOR_STEP = """\
FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
    fmi3Boolean  noSetFMUStatePriorToCurrentPoint,
    fmi3Boolean* enterEventMode,
    fmi3Boolean* terminateSimulation) {
  (void)noSetFMUStatePriorToCurrentPoint;  // unused
  if (!instance) return fmi3Error;
  // No step events and no reason to stop
  if (enterEventMode) *enterEventMode = fmi3False;
  if (terminateSimulation) *terminateSimulation = fmi3False;
  return fmi3OK;
}
"""

_GET_FMU_STATE = """\
FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance instance,
    fmi3FMUState* FMUState) {
  casadi_fmi_memory* m;
  pm_fmu_state* s;
  m = (casadi_fmi_memory*)instance;
  if (!m || !FMUState) return fmi3Error;
  // Reuse a state returned before, or allocate a new one
  s = (pm_fmu_state*)*FMUState;
  if (s && !pm_valid_state(s)) {
    pm_log(m, "fmi3GetFMUState: *FMUState is not an FMU state of this model");
    return fmi3Error;
  }
  if (!s) s = (pm_fmu_state*)malloc(sizeof(pm_fmu_state));
  if (!s) {
    pm_log(m, "fmi3GetFMUState: out of memory");
    return fmi3Error;
  }
  pm_save(m, s);
  *FMUState = s;
  return fmi3OK;
}
"""

_SET_FMU_STATE = """\
FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance instance,
    fmi3FMUState  FMUState) {
  casadi_fmi_memory* m;
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (!FMUState || !pm_valid_state((const pm_fmu_state*)FMUState)) {
    pm_log(m, "fmi3SetFMUState: not an FMU state of this model");
    return fmi3Error;
  }
  pm_restore(m, (const pm_fmu_state*)FMUState);
  return fmi3OK;
}
"""

_FREE_FMU_STATE = """\
FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance instance,
    fmi3FMUState* FMUState) {
  if (!instance || !FMUState) return fmi3Error;
  free(*FMUState);
  *FMUState = 0;
  return fmi3OK;
}
"""

_SERIALIZED_SIZE = """\
FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance,
    fmi3FMUState FMUState,
    size_t* size) {
  (void)FMUState;  // every state has the same size
  if (!instance || !size) return fmi3Error;
  *size = sizeof(pm_fmu_state);
  return fmi3OK;
}
"""

_SERIALIZE = """\
FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance instance,
    fmi3FMUState FMUState,
    fmi3Byte serializedState[],
    size_t size) {
  casadi_fmi_memory* m;
  m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (!FMUState || !pm_valid_state((const pm_fmu_state*)FMUState)) {
    pm_log(m, "fmi3SerializeFMUState: not an FMU state of this model");
    return fmi3Error;
  }
  if (!serializedState || size != sizeof(pm_fmu_state)) {
    pm_log(m, "fmi3SerializeFMUState: buffer of %u bytes, need %u", (unsigned)size,
      (unsigned)sizeof(pm_fmu_state));
    return fmi3Error;
  }
  memcpy(serializedState, FMUState, sizeof(pm_fmu_state));
  return fmi3OK;
}
"""

_DESERIALIZE = """\
FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance instance,
    const fmi3Byte serializedState[],
    size_t size,
    fmi3FMUState* FMUState) {
  casadi_fmi_memory* m;
  pm_fmu_state tmp;
  pm_fmu_state* s;
  m = (casadi_fmi_memory*)instance;
  if (!m || !FMUState) return fmi3Error;
  if (!serializedState || size != sizeof(pm_fmu_state)) {
    pm_log(m, "fmi3DeserializeFMUState: %u bytes, expected %u", (unsigned)size,
      (unsigned)sizeof(pm_fmu_state));
    return fmi3Error;
  }
  memcpy(&tmp, serializedState, sizeof tmp);
  if (!pm_valid_state(&tmp)) {
    pm_log(m, "fmi3DeserializeFMUState: not a serialized FMU state of this model");
    return fmi3Error;
  }
  s = (pm_fmu_state*)*FMUState;
  if (s && !pm_valid_state(s)) {
    pm_log(m, "fmi3DeserializeFMUState: *FMUState is not an FMU state of this model");
    return fmi3Error;
  }
  if (!s) s = (pm_fmu_state*)malloc(sizeof(pm_fmu_state));
  if (!s) {
    pm_log(m, "fmi3DeserializeFMUState: out of memory");
    return fmi3Error;
  }
  memcpy(s, &tmp, sizeof tmp);
  *FMUState = s;
  return fmi3OK;
}
"""

FUNCTIONS = {
    "fmi3Reset": _RESET,
    "fmi3InstantiateModelExchange": _INSTANTIATE,
    "fmi3InstantiateCoSimulation": _INSTANTIATE_CS,
    "fmi3DoStep": _DO_STEP,
    "fmi3FreeInstance": _FREE_INSTANCE,
    "fmi3SetFloat64": _SET_FLOAT64,
    "fmi3GetFloat64": _GET_FLOAT64,
    "fmi3ExitInitializationMode": _EXIT_INIT,
    "fmi3SetTime": _SET_TIME,
    "fmi3CompletedIntegratorStep": _COMPLETED_INTEGRATOR_STEP,
    "fmi3GetFMUState": _GET_FMU_STATE,
    "fmi3SetFMUState": _SET_FMU_STATE,
    "fmi3FreeFMUState": _FREE_FMU_STATE,
    "fmi3SerializedFMUStateSize": _SERIALIZED_SIZE,
    "fmi3SerializeFMUState": _SERIALIZE,
    "fmi3DeserializeFMUState": _DESERIALIZE,
}
"""Replacement text of whole generated functions, by name."""

EVENT_INDICATORS_OLD = """\
#else
  // No zero crossings
  return fmi3Fatal;
#endif
"""

EVENT_INDICATORS_NEW = """\
#else
  // No zero crossings: nothing to report
  (void)instance;  // unused
  (void)eventIndicators;  // unused
  return nEventIndicators == 0 ? fmi3OK : fmi3Error;
#endif
"""

DERIVATIVE_ANCHOR = """\
  // Cast to memory struct
  m = (casadi_fmi_memory*)instance;
"""

DIRECTIONAL_CHECK = """\
  if (!m) return fmi3Error;
  {
    size_t n_known = 0, n_unknown = 0;
    if (pm_check_vrs(m, "fmi3GetDirectionalDerivative", knowns, nKnowns, &n_known)
        || pm_check_vrs(m, "fmi3GetDirectionalDerivative", unknowns, nUnknowns, &n_unknown)) {
      return fmi3Error;
    }
    if (n_known != nSeed || n_unknown != nSensitivity) {
      pm_log(m, "fmi3GetDirectionalDerivative: seed/sensitivity sizes do not match");
      return fmi3Error;
    }
  }
"""

ADJOINT_CHECK = DIRECTIONAL_CHECK.replace(
    "fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative"
).replace(
    "n_known != nSeed || n_unknown != nSensitivity", "n_unknown != nSeed || n_known != nSensitivity"
)
