/* A lift as a lab would write it for its own tool: an FMI 2.0 co-simulation FMU in plain C
 * against the FMI 2.0 headers (fmi2Functions.h, as FMPy ships them in fmpy/c-code).
 *
 * Circuit: a pump turned at the commanded speed (an ideal drive: no motor, no converter),
 * a line volume, a normally closed poppet valve to a single-acting cylinder lifting a mass,
 * and a relief valve from the line to the tank. Pressures are gauge, the tank is at 0.
 *
 *   pump     q_out = n*Vth/60 - (1 - eta_vol)*|n*Vth/60|, torque Vth/(2 pi)*p_pump + Tv*omega
 *   poppet   ds/dt = (cmd - s)/tau; q_v = s*kv*dp/sqrt(|dp| + p_lam), kv = Q_nom/sqrt(dp_nom)
 *   relief   q_r = min(Q_max, k_open*(p_pump - p_crack)) above p_crack, else 0
 *   line     dp_pump/dt = Be/V_line*(q_out - q_v - q_r)
 *   cylinder dp_cyl/dt  = Be/max(V0 + A*x, V_min)*(q_v - A*v)
 *   mass     m*dv/dt = p_cyl*A - b*v - Fc*tanh(v/1e-4) - m*g, end stops at 0 and L
 *
 * Integration: explicit Euler on the pressures and the valve, semi-implicit (symplectic)
 * Euler on the mass, fixed internal step h_int (2 us: the line's fastest time constant,
 * through the poppet's laminar region, is ~7 us), as many internal steps as fit in the
 * communication step. No iteration: a fixed cost per doStep.
 *
 * Variables (valueReference: name [unit]): see modelDescription.xml beside this file. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

enum {
    /* inputs */
    VR_N_REF = 0, VR_VALVE_CMD = 1,
    /* outputs */
    VR_N = 10, VR_TORQUE = 11, VR_P_PUMP = 12, VR_P_CYL = 13, VR_X = 14, VR_V = 15,
    VR_P_SHAFT = 16, VR_E_SHAFT = 17, VR_E_HYD = 18, VR_E_POT = 19, VR_Q_RELIEF = 20,
    /* parameters */
    VR_VTH = 30, VR_ETA = 31, VR_TV = 32, VR_VLINE = 33, VR_BE = 34, VR_PMIN = 35,
    VR_QNOM = 36, VR_DPNOM = 37, VR_PLAM = 38, VR_TAU = 39, VR_PCRACK = 40, VR_KOPEN = 41,
    VR_QMAX = 42, VR_A = 43, VR_V0 = 44, VR_VMIN = 45, VR_L = 46, VR_B = 47, VR_FC = 48,
    VR_MPAY = 49, VR_MREST = 50, VR_G = 51, VR_X0 = 52, VR_HINT = 53,
    N_VR = 54
};

#define RPM (3.14159265358979323846 / 30.0)   /* rad/s per rpm */
#define BAR 1e5                               /* Pa per bar */

typedef struct {
    double r[N_VR];              /* every variable by value reference, in the FMU's units */
    double s;                    /* poppet opening 0..1 */
    double pP, pC;               /* line and cylinder pressure [Pa] */
    double t;
    int initialized;
    fmi2CallbackFunctions cb;
    char name[64];
} Lift;

static void defaults(Lift *m) {
    double *r = m->r;
    memset(r, 0, sizeof m->r);
    r[VR_VTH] = 13.3e-6; r[VR_ETA] = 0.95; r[VR_TV] = 0.017265;
    r[VR_VLINE] = 0.3e-3; r[VR_BE] = 1400e6; r[VR_PMIN] = -0.9e5;
    r[VR_QNOM] = 40.0 / 60000.0; r[VR_DPNOM] = 2.3478e5; r[VR_PLAM] = 0.05e5; r[VR_TAU] = 0.03;
    r[VR_PCRACK] = 200e5; r[VR_KOPEN] = 4.0 / 60000.0 / 1e5; r[VR_QMAX] = 60.0 / 60000.0;
    r[VR_A] = 0.0028; r[VR_V0] = 0.5e-3; r[VR_VMIN] = 0.05e-3; r[VR_L] = 1.82;
    r[VR_B] = 5500.0; r[VR_FC] = 0.01;
    r[VR_MPAY] = 920.0; r[VR_MREST] = 2127.15; r[VR_G] = 9.80665; r[VR_X0] = 0.0;
    r[VR_HINT] = 2e-6;
}

static double mass(const Lift *m) { return m->r[VR_MPAY] + m->r[VR_MREST]; }

static void initial_state(Lift *m) {
    double *r = m->r;
    m->s = 0.0; m->pP = 0.0; m->t = 0.0;
    r[VR_X] = r[VR_X0]; r[VR_V] = 0.0;
    m->pC = r[VR_X0] > 0.0 ? mass(m) * r[VR_G] / r[VR_A] : 0.0;
    r[VR_E_SHAFT] = r[VR_E_HYD] = 0.0;
}

static void outputs(Lift *m, double omega, double qr) {
    double *r = m->r;
    double T = r[VR_VTH] / (2.0 * 3.14159265358979323846) * m->pP + r[VR_TV] * omega;
    r[VR_N] = omega / RPM;
    r[VR_TORQUE] = T;
    r[VR_P_PUMP] = m->pP / BAR;
    r[VR_P_CYL] = m->pC / BAR;
    r[VR_P_SHAFT] = T * omega;
    r[VR_E_POT] = mass(m) * r[VR_G] * r[VR_X];
    r[VR_Q_RELIEF] = qr;
}

static void advance(Lift *m, double H) {
    double *r = m->r;
    int n = (int)ceil(H / r[VR_HINT] - 1e-9);
    if (n < 1) n = 1;
    double h = H / n;
    double omega = r[VR_N_REF] * RPM;
    double qth = omega * r[VR_VTH] / (2.0 * 3.14159265358979323846);
    double qout = qth - (1.0 - r[VR_ETA]) * fabs(qth);
    double kv = r[VR_QNOM] / sqrt(r[VR_DPNOM]);
    double target = r[VR_VALVE_CMD] > 0.5 ? 1.0 : 0.0;
    double M = mass(m), W = M * r[VR_G], A = r[VR_A];
    double x = r[VR_X], v = r[VR_V], qr = 0.0;
    for (int i = 0; i < n; i++) {
        double dp = m->pP - m->pC;
        double qv = m->s * kv * dp / sqrt(fabs(dp) + r[VR_PLAM]);
        qr = r[VR_KOPEN] * (m->pP - r[VR_PCRACK]);
        if (qr < 0.0) qr = 0.0;
        if (qr > r[VR_QMAX]) qr = r[VR_QMAX];
        double F = m->pC * A - r[VR_B] * v - r[VR_FC] * tanh(v / 1e-4) - W;
        v += h * F / M;
        x += h * v;
        if (x <= 0.0) { x = 0.0; if (v < 0.0) v = 0.0; }
        if (x >= r[VR_L]) { x = r[VR_L]; if (v > 0.0) v = 0.0; }
        double VC = r[VR_V0] + A * x;
        if (VC < r[VR_VMIN]) VC = r[VR_VMIN];
        double T = r[VR_VTH] / (2.0 * 3.14159265358979323846) * m->pP + r[VR_TV] * omega;
        r[VR_E_SHAFT] += T * omega * h;
        r[VR_E_HYD] += qout * m->pP * h;
        m->pP += h * r[VR_BE] / r[VR_VLINE] * (qout - qv - qr);
        m->pC += h * r[VR_BE] / VC * (qv - A * v);
        if (m->pP < r[VR_PMIN]) m->pP = r[VR_PMIN];
        if (m->pC < r[VR_PMIN]) m->pC = r[VR_PMIN];
        m->s += h * (target - m->s) / r[VR_TAU];
    }
    r[VR_X] = x; r[VR_V] = v;
    outputs(m, omega, qr);
}

/* ---- FMI 2.0 ------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"))
        return NULL;
    Lift *m = calloc(1, sizeof(Lift));
    if (!m) return NULL;
    if (cb) m->cb = *cb;
    strncpy(m->name, name ? name : "lift", sizeof m->name - 1);
    defaults(m);
    initial_state(m);
    outputs(m, 0.0, 0.0);
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol,
                               fmi2Real t0, fmi2Boolean stopDef, fmi2Real t1) {
    (void)tolDef; (void)tol; (void)stopDef; (void)t1;
    ((Lift *)c)->t = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lift *m = c;
    initial_state(m);
    outputs(m, m->r[VR_N_REF] * RPM, 0.0);
    m->initialized = 1;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Lift *m = c; defaults(m); initial_state(m); outputs(m, 0.0, 0.0); m->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Lift *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR) return fmi2Error;
        v[i] = m->r[vr[i]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Lift *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR || (vr[i] >= VR_N && vr[i] < VR_VTH)) return fmi2Error;
        m->r[vr[i]] = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c; (void)s; (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Lift *m = c; (void)noSetPrior;
    if (!m->initialized || !(h > 0.0)) return fmi2Error;
    advance(m, h);
    m->t = t + h;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Lift *m = c;
    if (k == fmi2LastSuccessfulTime) { *v = m->t; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
