// The fused control step of acship: TDC (eq. 17-18) or AC-TDC (eq. 23) with the
// closed-form HDP learner of acship/learning/fast.py, the zero-order-held disturbance (eq. 3, 4,
// 53; D5-D8) and the RK4 plant (eq. 1, D1-D6), for B ships and a chunk [k0, k1) of control
// steps in one call.
//
// Plain C++17, no torch headers (a build takes a few seconds).  The kernel is a template on its
// scalar type T, instantiated for double (fused_run) and float (fused_run_f32, a float32 run):
// the caller (episode.py) passes the per-ship arrays, inputs and outputs, in T (contiguous, but
// for Gamma_tilde's strides), and the parameters (IParam, DParam, the learning rates) as int64
// and float64 whatever T.  A parameter is rounded to T where the kernel uses it, once, as torch
// rounds a Python float in an operation on a float32 tensor; a constant derived from parameters
// (h^2, the RK4 stage weights, the actor loop's step factor) is formed in double first and then
// rounded, as the eager path forms it in Python.  For T = double nothing is rounded.
// Layout and conventions:
//
// - Ships are processed in blocks of W lanes (one ship per lane, "ship-last" vectors of GCC's
//   vector extension).  A block whose ships run out is padded with clones of the last ship;
//   clones are computed and never written.  Every ship therefore runs through the same vector
//   instructions whatever B, its lane or its thread: ship i's numbers do not depend on B or on
//   the thread count, bit for bit.  Built with -ffp-contract=off, so the compiler
//   fuses no multiply-add on its own; the hot loops fuse them explicitly (fmadd below), the
//   same instruction for every lane.
// - A block's whole state (weights, TDC histories, metric sums, ...) lives in the caller's
//   `blob` between calls, so an episode can be run in chunks (progress, interrupts); within a
//   call it is copied to an aligned per-thread buffer and stays in L1/L2 for the whole chunk.
// - Every output entry of a valid ship in the chunk's rows is written exactly once: a value
//   while the ship is alive, NaN from its divergence step on (the runner's convention), so the
//   caller may hand in uninitialised arrays.
//
// Ships never interact, so the parallel loop is over blocks, whole chunks at a time: OpenMP
// threads, or std::thread where the compiler has no OpenMP (docs/KERNEL.md).

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <thread>
#include <vector>
#ifdef _OPENMP
#include <omp.h>
#endif

// The vector path, chosen at build time (build.py passes -DACSHIP_ISA=n with the matching -m flags;
// docs/KERNEL.md): 3 AVX-512 (8 double / 16 float lanes, explicit AVX-512F instructions), 2 AVX2 +
// FMA (4 / 8 lanes, explicit AVX2 and FMA instructions), 1 portable (GCC / Clang vector extensions,
// 4 / 8 lanes, any target: NEON on ARM64).  Every path runs the same maths: the same operations in
// the same order, a * b + c fused in one rounding (fmadd below) in the same places; only the
// first reciprocal of the tanh's quotient differs (tanh_div), and the Newton steps that follow
// converge to the same one, so a ship's numbers are the same on every path (tested to 1e-12 in
// float64 over whole episodes).  Without ACSHIP_ISA, the best the target has.
#ifndef ACSHIP_ISA
#if defined(__AVX512F__)
#define ACSHIP_ISA 3
#elif defined(__AVX2__) && defined(__FMA__)
#define ACSHIP_ISA 2
#else
#define ACSHIP_ISA 1
#endif
#endif
#if ACSHIP_ISA == 3 && !defined(__AVX512F__)
#error "ACSHIP_ISA=3 (avx512) needs a target with AVX-512F (-mavx512f or -march=native)"
#elif ACSHIP_ISA == 2 && !(defined(__AVX2__) && defined(__FMA__))
#error "ACSHIP_ISA=2 (avx2) needs a target with AVX2 and FMA (-mavx2 -mfma or -march=native)"
#elif ACSHIP_ISA < 1 || ACSHIP_ISA > 3
#error "ACSHIP_ISA must be 1 (portable), 2 (avx2) or 3 (avx512)"
#endif
#define ACSHIP_AVX512 (ACSHIP_ISA == 3)
#define ACSHIP_AVX2 (ACSHIP_ISA == 2)
#if ACSHIP_AVX512 || ACSHIP_AVX2
#include <immintrin.h>
#endif

// GCC's flow analysis reads a lane-by-lane fill of a vector (v[l] = ...) as a use before set
#ifndef __clang__
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
// the vector types' calling convention differs with the target's registers: these functions are
// all internal, so nothing crosses a boundary compiled for another target
#pragma GCC diagnostic ignored "-Wpsabi"

namespace {

// Lanes per block: one register of the path's width, 8 doubles or 16 floats on AVX-512 (two AVX2,
// four SSE2), 4 doubles or 8 floats on AVX2 and on the portable path (two NEON registers on
// ARM64).  A lane computes the same numbers whatever the width: W only groups ships.  16 doubles
// on AVX-512 (two registers per vector, more independent work per loop step) measured 4x slower:
// GCC spills the halves.
constexpr int VECTOR_BYTES = ACSHIP_AVX512 ? 64 : 32;
template <typename T> struct Simd;
template <> struct Simd<double> {
    static constexpr int W = VECTOR_BYTES / sizeof(double);
    typedef double V __attribute__((vector_size(VECTOR_BYTES)));
    typedef int64_t I __attribute__((vector_size(VECTOR_BYTES)));   // lane masks, bits
};
template <> struct Simd<float> {
    static constexpr int W = VECTOR_BYTES / sizeof(float);
    typedef float V __attribute__((vector_size(VECTOR_BYTES)));
    typedef int32_t I __attribute__((vector_size(VECTOR_BYTES)));
};
template <typename T> constexpr int W = Simd<T>::W;
template <typename T> using vec = typename Simd<T>::V;
template <typename T> using ivec = typename Simd<T>::I;
typedef vec<double> vd;
typedef ivec<double> vl;
typedef vec<float> vf;
typedef ivec<float> vi;

template <typename T> constexpr T NaN = std::numeric_limits<T>::quiet_NaN();

// ------------------------------------------------------------------ parameters (ABI)
// The three argument arrays of fused_run, each listed once here as an X-macro (enum constant,
// name): the enums below and fused_abi_names() come from these lists, and acship/fused/abi.py,
// which describes every entry (meaning, shape, dtype), is checked against fused_abi_names() name
// by name when the library is loaded.  ACSHIP_ABI_VERSION is defined by the build from abi.py.
#ifndef ACSHIP_ABI_VERSION
#error "ACSHIP_ABI_VERSION is set by acship/fused/build.py from acship/fused/abi.py (-DACSHIP_ABI_VERSION=n)"
#endif
// Integer parameters (int64).
#define ACSHIP_IPARAMS(X) \
    X(I_B, B) X(I_T, T) X(I_K0, k0) X(I_K1, k1) X(I_NA, Na) X(I_NC, Nc) X(I_KIND, kind) \
    X(I_VELOCITY, velocity) X(I_TDE, tde) X(I_FRAME, frame) X(I_ACTOR, actor) X(I_CSTEP, critic_step) \
    X(I_ASTEP, actor_step) X(I_AGRAD, actor_gradient) X(I_LEARNING, learning) X(I_SUBSTEPS, substeps) \
    X(I_THREADS, threads) X(I_NC_CAP, n_c) X(I_NA_CAP, n_a) X(I_K_AFTER, k_after) \
    X(I_N_WSHIPS, n_weight_ships) X(I_GT_STRIDE_K, g_tilde_stride_k) X(I_GT_STRIDE_B, g_tilde_stride_b) \
    X(I_ACTUATOR, actuator) X(I_N_ACT_REC, n_act_rec) X(I_ENV_MODE, env_mode) X(I_ENV_FRAME, env_action_frame)
// Float parameters (float64 for either T): (enum constant, name, values); an n-vector takes n slots.
#define ACSHIP_DPARAMS(X) \
    X(D_H, h, 1) X(D_POS_BOUND, position_bound, 1) X(D_VEL_BOUND, velocity_bound, 1) X(D_MBAR, mbar, 3) \
    X(D_KP, kp, 3) X(D_KD, kd, 3) X(D_GAIN, gain, 3) X(D_FIXED_GAIN, fixed_gain, 3) X(D_M, M, 9) \
    X(D_MINV, Minv, 9) X(D_DAMP, damping, 15) X(D_SCALE, action_scale, 1) X(D_NLMS_EPS, nlms_eps, 1) \
    X(D_TOL_C, tol_c, 1) X(D_TOL_A, tol_a, 1) X(D_ZETA, zeta, 1) X(D_REWARD_W, reward_weight, 1) \
    X(D_DET_SCALE, deterministic_scale, 1) X(D_ETA0, eta0, 3) X(D_NU0, nu0, 3) X(D_ACT_MAX, act_max, 3) \
    X(D_ACT_RATE, act_rate_max, 3) X(D_ACT_TC, act_time_constant, 3) X(D_CS2_THRUST, cs2_thrust, 5) \
    X(D_CS2_LIFT, cs2_lift, 4) X(D_CS2_SLIP, cs2_slip, 2) X(D_CS2_BOUNDS, cs2_bounds, 5) X(D_CS2_BC, cs2_Bc, 15) \
    X(D_CS2_PINV, cs2_pinv, 15) X(D_CS2_TOL, cs2_tol, 2) X(D_SCALE_DIRECT, action_scale_direct, 1)
// Pointers (shapes and dtypes: abi.py POINTER_TABLE).  W_a2 and W_c2 are read at k0 = 0 and get the
// final (or frozen) weights; every output entry of a valid ship is written (see the top).
#define ACSHIP_PPARAMS(X) \
    X(P_ETA_D, eta_d) X(P_ETA_D_DOT, eta_d_dot) X(P_ETA_D_DDOT, eta_d_ddot) X(P_G_TILDE, g_tilde) \
    X(P_DET_MASK, det_mask) X(P_RHO, rho) X(P_STATE_POS, state_pos) X(P_STEP_POS, step_pos) \
    X(P_WA1, W_a1) X(P_WA2, W_a2) X(P_WC1, W_c1) X(P_WC2, W_c2) X(P_WSLOT, wslot) X(P_WA_T, W_a_t) \
    X(P_WC_T, W_c_t) X(P_ETA, eta) X(P_NU, nu) X(P_U, U) X(P_GAMMA, gamma) X(P_GAMMA_TILDE, gamma_tilde) \
    X(P_U_TDC, u_tdc) X(P_U_AC, u_ac) X(P_J, J) X(P_E_C, e_c) X(P_E_A, e_a) X(P_N_C, n_critic_steps) \
    X(P_N_A, n_actor_steps) X(P_RHO_C, rho_c) X(P_RHO_A, rho_a) X(P_METRICS, metrics) \
    X(P_DIV_STEP, diverged_step) X(P_REASON, reason) X(P_DIV_STATE, div_state) X(P_BLOB, blob) \
    X(P_TAU_DEMAND, tau_demand) X(P_TAU_APPLIED, tau_applied) X(P_SATURATED, saturated) X(P_ACT_REC, act_rec) \
    X(P_U_APPLIED, U_applied)

// Pointers of fused_env_step, one control step of the vector env's ships (each at its own step k_i):
// inputs, then the outputs (fresh arrays, shapes and dtypes: abi.py ENV_POINTER_TABLE).
#define ACSHIP_EPARAMS(X) \
    X(E_ETA_D, eta_d) X(E_ETA_D_DOT, eta_d_dot) X(E_ETA_D_DDOT, eta_d_ddot) X(E_G_TILDE, g_tilde) \
    X(E_DET_MASK, det_mask) X(E_K, k) X(E_ACTION, action) X(E_ETA, eta) X(E_NU, nu) X(E_ETA1, eta_1) \
    X(E_ETA2, eta_2) X(E_UPREV, u_prev) X(E_UTDC, u_tdc) X(E_ETA_OUT, eta_out) X(E_NU_OUT, nu_out) \
    X(E_ETA1_OUT, eta_1_out) X(E_ETA2_OUT, eta_2_out) X(E_UPREV_OUT, u_prev_out) X(E_U_OUT, U_out) \
    X(E_UTDC_OUT, u_tdc_out) X(E_E_OUT, e_out) X(E_EDOT_OUT, e_dot_out) X(E_ACTION_OUT, action_out) \
    X(E_BAD_OUT, bad_out) X(E_ACT_STATE, act_state) X(E_ACT_STATE_OUT, act_state_out)

#define ACSHIP_ENUM2(e, name) e,
#define ACSHIP_ENUM3(e, name, n) e, e##_LAST_ = e + (n) - 1,
enum IParam { ACSHIP_IPARAMS(ACSHIP_ENUM2) I_COUNT };
enum DParam { ACSHIP_DPARAMS(ACSHIP_ENUM3) D_COUNT };
enum PParam { ACSHIP_PPARAMS(ACSHIP_ENUM2) P_COUNT };
enum EParam { ACSHIP_EPARAMS(ACSHIP_ENUM2) E_COUNT };

// D31 sums per ship in P_METRICS: window w (0: all samples, 1: t >= t_after) at w * 13 +; with an
// actuator, the steps in saturation and the total variation of the applied U (LOOP: record, metrics)
enum { M_SQ = 0, M_IAE = 3, M_MAX = 6, M_EFFORT = 9, M_TV = 10, M_SAT = 11, M_TV_APPLIED = 12, M_PER_WINDOW = 13 };
// actuator kinds (I_ACTUATOR): the demand applied exactly, the limits model, CyberShip II's actuators
enum { ACT_IDEAL = 0, ACT_LIMITS = 1, ACT_CS2 = 2 };

// ------------------------------------------------------------------ vector helpers
template <typename T> inline vec<T> splat(T x) { return vec<T>{} + x; }
inline vd vabs(vd x) { return (vd)((vl)x & (vl{} + 0x7fffffffffffffffLL)); }
inline vf vabs(vf x) { return (vf)((vi)x & (vi{} + 0x7fffffff)); }
// bit l set where lane l of the mask m is set (movemask on AVX2: the lane-by-lane loop would go
// through general registers there)
#if ACSHIP_AVX2
inline unsigned lane_bits(vl m) { return (unsigned)_mm256_movemask_pd((__m256d)m); }
inline unsigned lane_bits(vi m) { return (unsigned)_mm256_movemask_ps((__m256)m); }
#else
template <typename M> inline unsigned lane_bits(M m) {
    unsigned r = 0;
    for (int l = 0; l < (int)(sizeof(M) / sizeof(m[0])); ++l) r |= (unsigned)(m[l] != 0) << l;
    return r;
}
#endif
template <typename M> inline bool any(M m) {
#if ACSHIP_AVX2
    return lane_bits(m) != 0;
#else
    bool r = false;
    for (int l = 0; l < (int)(sizeof(M) / sizeof(m[0])); ++l) r |= m[l] != 0;
    return r;
#endif
}

// a * b + c and c - a * b in one rounding on every path: explicit instructions on AVX-512 and
// AVX2 (contraction is off, so the compiler fuses nothing on its own), a lane-wise fma on the
// portable path (one vector multiply-add where the target has one: NEON, FMA3; a correctly rounded
// library call where it has none).  Every lane runs the same operation either way.
#if ACSHIP_AVX512
inline vd fmadd(vd a, vd b, vd c) { return (vd)_mm512_fmadd_pd((__m512d)a, (__m512d)b, (__m512d)c); }
inline vd fnmadd(vd a, vd b, vd c) { return (vd)_mm512_fnmadd_pd((__m512d)a, (__m512d)b, (__m512d)c); }
inline vf fmadd(vf a, vf b, vf c) { return (vf)_mm512_fmadd_ps((__m512)a, (__m512)b, (__m512)c); }
inline vf fnmadd(vf a, vf b, vf c) { return (vf)_mm512_fnmadd_ps((__m512)a, (__m512)b, (__m512)c); }
#elif ACSHIP_AVX2
inline vd fmadd(vd a, vd b, vd c) { return (vd)_mm256_fmadd_pd((__m256d)a, (__m256d)b, (__m256d)c); }
inline vd fnmadd(vd a, vd b, vd c) { return (vd)_mm256_fnmadd_pd((__m256d)a, (__m256d)b, (__m256d)c); }
inline vf fmadd(vf a, vf b, vf c) { return (vf)_mm256_fmadd_ps((__m256)a, (__m256)b, (__m256)c); }
inline vf fnmadd(vf a, vf b, vf c) { return (vf)_mm256_fnmadd_ps((__m256)a, (__m256)b, (__m256)c); }
#else
template <typename V> inline V fmadd(V a, V b, V c) {
    V r;
    for (int l = 0; l < (int)(sizeof(V) / sizeof(a[0])); ++l) r[l] = std::fma(a[l], b[l], c[l]);   // fmaf: float
    return r;
}
template <typename V> inline V fnmadd(V a, V b, V c) {
    V r;
    for (int l = 0; l < (int)(sizeof(V) / sizeof(a[0])); ++l) r[l] = std::fma(-a[l], b[l], c[l]);
    return r;
}
#endif

// n / d for the tanh below, d never 0, subnormal or infinite there (it lies in [4.8e3, 1e20]).
// AVX-512: a 14-bit reciprocal, two Newton steps (one for float: 28 bits) and one residual
// correction (within an ulp of the quotient), which keeps the divider, the bottleneck of a
// division per tanh, free.  AVX2: the 12-bit float reciprocal of d rounded to float (d is within
// float range), a third-order step (36 bits) and a Newton step (two Newton steps for float), and
// the same correction.  Portable: the
// divided reciprocal 1 / d, one Newton step and the same correction.  Newton's steps converge to
// the same reciprocal from any of these starts, so the three paths give the same quotient (tested
// over whole episodes, tests/test_fused_paths.py).
inline vd tanh_div(vd n, vd d) {
#if ACSHIP_AVX512 || ACSHIP_AVX2
    const vd one = splat(1.0);
#if ACSHIP_AVX512
    vd y = (vd)_mm512_rcp14_pd((__m512d)d);
    y = fmadd(y, fnmadd(d, y, one), y);
#else
    vd y = (vd)_mm256_cvtps_pd(_mm_rcp_ps(_mm256_cvtpd_ps((__m256d)d)));
    const vd e = fnmadd(d, y, one);
    y = fmadd(y, fmadd(e, e, e), y);      // a third-order step: 12 -> 36 bits
#endif
    y = fmadd(y, fnmadd(d, y, one), y);
    const vd q = n * y;
    return fmadd(fnmadd(d, q, n), y, q);
#else
    vd y = 1.0 / d;                       // the reciprocal the Newton steps above converge to
    y = fmadd(y, fnmadd(d, y, splat(1.0)), y);
    const vd q = n * y;
    return fmadd(fnmadd(d, q, n), y, q);
#endif
}
inline vf tanh_div(vf n, vf d) {
#if ACSHIP_AVX512 || ACSHIP_AVX2
    const vf one = splat(1.0f);
#if ACSHIP_AVX512
    vf y = (vf)_mm512_rcp14_ps((__m512)d);
#else
    vf y = (vf)_mm256_rcp_ps((__m256)d);
    y = fmadd(y, fnmadd(d, y, one), y);
#endif
    y = fmadd(y, fnmadd(d, y, one), y);
    const vf q = n * y;
    return fmadd(fnmadd(d, q, n), y, q);
#else
    vf y = 1.0f / d;
    y = fmadd(y, fnmadd(d, y, splat(1.0f)), y);
    const vf q = n * y;
    return fmadd(fnmadd(d, q, n), y, q);
#endif
}

// tanh for W lanes at once, within a few ulp (Cephes' tanh and exp, one quotient).
//   |x| < 0.625:  tanh x = x + x s P(s) / Q(s), s = x^2       (rational minimax, Cephes tanh.c)
//   |x| >= 0.625: tanh x = sign(x) (e - 1) / (e + 1), e = exp(2|x|) = 2^n (q + p) / (q - p)
//                 with 2|x| = n ln2 + r, p = r P(r^2), q = Q(r^2)  (Cephes exp.c), so that
//                 tanh = (2^n (q + p) - (q - p)) / (2^n (q + p) + (q - p)).
// Both branches are computed and blended per lane, so a lane's value does not depend on its
// neighbours.  NaN propagates; |x| > 22 gives +-1 exactly (as tanh rounds there).
inline vd tanh_small(vd x, vd& den) {   // x + x s P(s) / Q(s) as (num, den)
    const vd s = x * x;
    const vd Ps = fmadd(fmadd(splat(-9.64399179425052238628E-1), s, splat(-9.92877231001918586564E1)), s,
                        splat(-1.61468768441708447952E3));
    den = fmadd(fmadd(s + 1.12811678491632931402E2, s, splat(2.23548839060100448583E3)), s,
                splat(4.84406305325125486048E3));
    return fmadd(x * s, Ps, x * den);
}
inline vd tanh_large(vd z, vl sign, vd& den) {  // sign (e - 1) / (e + 1), e = exp(2z), as (num, den)
    vd t = z + z;
    t = (t > 44.0) ? splat(44.0) : t;                              // exp(44) -> tanh = 1 exactly
    const vd biased = fmadd(t, splat(1.4426950408889634073599), splat(6755399441055744.0));   // 1.5 2^52 + n
    const vd nd = biased - 6755399441055744.0;
    const vd r = fnmadd(nd, splat(1.42860682030941723212E-6), fnmadd(nd, splat(6.93145751953125E-1), t));
    const vd rr = r * r;
    const vd p = r * fmadd(fmadd(splat(1.26177193074810590878E-4), rr, splat(3.02994407707441961300E-2)), rr,
                           splat(9.99999999999999999910E-1));
    const vd q = fmadd(fmadd(fmadd(splat(3.00198505138664455042E-6), rr, splat(2.52448340349684104192E-3)), rr,
                             splat(2.27265548208155028766E-1)), rr, splat(2.00000000000000000009E0));
#if ACSHIP_AVX512
    const vl ni = __builtin_convertvector(nd, vl);
#else   // no double -> int64 conversion below AVX-512: n from the bits (the ulp of 1.5 2^52 is 1)
    const vl ni = (vl)biased - (vl)splat(6755399441055744.0);
#endif
    const vd A = (vd)((ni + 1023) << 52) * (q + p), Bq = q - p;
    den = A + Bq;
    return (vd)((vl)(A - Bq) | sign);
}
inline vd vtanh(vd x) {
    const vl sign = (vl)x & (vl{} + (int64_t)0x8000000000000000ULL);
    const vd z = (vd)((vl)x ^ sign);
    const vl small = z < 0.625;
#if ACSHIP_AVX2
    const unsigned bits = lane_bits(small);
    const bool any_small = bits != 0, all_small = bits == (1u << W<double>) - 1;
#else
    bool any_small = false, all_small = true;
    for (int l = 0; l < W<double>; ++l) { any_small |= small[l] != 0; all_small &= small[l] != 0; }
#endif
    vd num, den;
    // a branch only skips work: each lane takes its own branch's value whichever are computed
    if (all_small) {
        num = tanh_small(x, den);
    } else if (!any_small) {
        num = tanh_large(z, sign, den);
    } else {
        vd den_s, den_l;
        const vd num_s = tanh_small(x, den_s), num_l = tanh_large(z, sign, den_l);
        num = small ? num_s : num_l;
        den = small ? den_s : den_l;
    }
    return tanh_div(num, den);
}

// tanh for 16 float lanes, within a few float ulp (Cephes' single-precision tanhf and expf):
//   |x| < 0.625:  tanh x = x + x s P(s), s = x^2                (polynomial minimax, tanhf.c: no quotient)
//   |x| >= 0.625: tanh x = sign(x) (e - 1) / (e + 1), e = exp(2|x|) = 2^n E(r)
//                 with 2|x| = n ln2 + r, E(r) = 1 + r + r^2 P(r)  (expf.c), one quotient.
// As for double: per-lane blend, NaN propagates, +-1 exactly for large |x|.
inline vf tanh_small(vf x) {
    const vf s = x * x;
    const vf P = fmadd(fmadd(fmadd(fmadd(splat(-5.70498872745E-3f), s, splat(2.06390887954E-2f)), s,
                                   splat(-5.37397155531E-2f)), s, splat(1.33314422036E-1f)), s,
                       splat(-3.33332819422E-1f));
    return fmadd(x * s, P, x);
}
inline vf tanh_large(vf z, vi sign, vf& den) {  // sign (e - 1) / (e + 1), e = exp(2z), as (num, den)
    vf t = z + z;
    t = (t > 44.0f) ? splat(44.0f) : t;                            // exp(44) -> tanh = 1 exactly
    const vf nd = fmadd(t, splat(1.44269504088896341f), splat(12582912.0f)) - 12582912.0f;   // n, rounded
    const vf r = fnmadd(nd, splat(-2.12194440E-4f), fnmadd(nd, splat(0.693359375f), t));
    const vf P = fmadd(fmadd(fmadd(fmadd(fmadd(splat(1.9875691500E-4f), r, splat(1.3981999507E-3f)), r,
                                         splat(8.3334519073E-3f)), r, splat(4.1665795894E-2f)), r,
                             splat(1.6666665459E-1f)), r, splat(5.0000001201E-1f));
    const vf E = fmadd(P, r * r, r) + 1.0f;
    const vi ni = __builtin_convertvector(nd, vi);
    const vf A = (vf)((ni + 127) << 23) * E;
    den = A + 1.0f;
    return (vf)((vi)(A - 1.0f) | sign);
}
inline vf vtanh(vf x) {
    const vi sign = (vi)x & (vi{} + (int32_t)0x80000000u);
    const vf z = (vf)((vi)x ^ sign);
    const vi small = z < 0.625f;
#if ACSHIP_AVX2
    const unsigned bits = lane_bits(small);
    const bool any_small = bits != 0, all_small = bits == (1u << W<float>) - 1;
#else
    bool any_small = false, all_small = true;
    for (int l = 0; l < W<float>; ++l) { any_small |= small[l] != 0; all_small &= small[l] != 0; }
#endif
    // a branch only skips work: each lane takes its own branch's value whichever are computed
    if (all_small) return tanh_small(x);
    vf den;
    const vf num = tanh_large(z, sign, den);
    const vf large = tanh_div(num, den);
    return any_small ? (small ? tanh_small(x) : large) : large;
}

// sigma(z) = tanh(z / 2) (eq. 31, D19)
template <typename V> inline V vsigma(V z) { return vtanh(0.5 * z); }

// [-pi, pi) as torch.remainder(x + pi, 2 pi) - pi (D15, controllers/tdc.py wrap_angle); pi and
// 2 pi rounded to T, as torch rounds them
template <typename T> inline T wrap(T x) {
    const T pi = (T)M_PI, two_pi = (T)(2.0 * M_PI);
    T m = std::fmod(x + pi, two_pi);
    if (m != 0 && m < 0) m += two_pi;
    return m - pi;
}

// ------------------------------------------------------------------ actuator parameters
// The actuator between controller and plant (LOOP: acship/plant/actuators/): `limits` (limits.py)
// and CyberShip II's propellers, rudders and bow thruster with the clipped weighted pseudo-inverse
// allocation (cybership2.py, Skjetne, Smogeli and Fossen 2004; Fossen 2021 Sec. 11.2.2).  Each value
// is rounded to T once; a constant the Python model forms from parameters (exp(-h / T_i), the rate
// steps, the lift peak) is formed in double first, as Python forms it, then rounded.
template <typename T> struct ActParams {
    // limits: bound, rate step rate_max h, lag a = exp(-h / T_i), impulse factor g = (T_i / h)(1 - a)
    T max[3], rate_h[3], lag_a[3], lag_g[3];
    // cybership2: thrust T_nn+, T_nu+, T_nn-, T_nu-, T_n3n3 and the branch slopes T_nu+ / T_nn+,
    // T_nu- / T_nn-; 4 T_nn+-, 2 T_nn+-
    T Tnn_p, Tnu_p, Tnn_m, Tnu_m, Tn3, up_slope, lo_slope, four_nn_p, four_nn_m, two_nn_p, two_nn_m;
    // rudder lift L_d+, L_dd+, L_d-, L_dd- and 4 L_dd, 2 L_dd, L_d^2, the lift peaks (delta*, g*) per sign
    T Ld[2], Ldd[2], four_ldd[2], two_ldd[2], g_pk[2], d_star[2], g_star[2], g_snap[2];
    T k_u, c_slip, n_max, n3_max, n_rate_h, delta_max, delta_step, T3_max, Bc[15], pinv[15], rtol, atol;
    bool n_rate_limited;
};

// ------------------------------------------------------------------ context
template <typename T> struct Ctx {
    int64_t B, steps, k0, k1, Na, Nc, kind, velocity, tde, frame, actor, cstep, astep, agrad, learning;
    int64_t substeps, threads, nc_cap, na_cap, k_after, n_wships, gt_sk, gt_sb, act, n_act_rec, env_mode, env_frame;
    T h, pos_b, vel_b, mbar[3], kp[3], kd[3], gain[3], fixed_gain[3], M[9], Minv[9], damp[15];
    T scale, nlms_eps, tol_c, tol_a, zeta, reward_w, det_scale, eta0[3], nu0[3], scale_direct;
    // the actuator (ActParams below): its parameters and the constants formed from them in double
    ActParams<T> ap;
    // formed in double, then rounded (see the top): h^2 (eq. 18), the RK4 step and stage weights
    T h2, dt, half_dt, sixth_dt;
    double h_d, scale_d;            // h and action_scale unrounded: t_k = k h (eq. 53), the actor step
    const T *eta_d, *eta_d_dot, *eta_d_ddot, *g_tilde;
    const double* rho;
    const uint8_t* det_mask;
    const int64_t *state_pos, *step_pos, *wslot;
    const T *Wa1, *Wc1;
    T *Wa2, *Wc2, *Wa_t, *Wc_t, *eta_o, *nu_o, *U_o, *gam_o, *gt_o, *utdc_o, *uac_o;
    T *J_o, *ec_o, *ea_o, *nc_o, *na_o, *rhoc_o, *rhoa_o, *metrics, *taud_o, *taua_o, *sat_o, *actrec_o, *uapp_o;
    int64_t *div_o, *reason_o;
    T* divstate_o;
    T* blob;
    // block layout, in vectors (W values each)
    int64_t o_eta, o_nu, o_eta1, o_eta2, o_uprev, o_omp, o_cprev, o_wa1, o_wa2, o_wc1, o_wc2;
    int64_t o_msq, o_miae, o_mmax, o_meff, o_mtv, o_muprev, o_alive, o_div, o_reason, o_dstate;
    int64_t o_act, o_msat, o_mtva, o_muaprev, n_vec;
};

template <typename T> void layout(Ctx<T>& c) {
    int64_t o = 0;
    auto take = [&o](int64_t n) { int64_t r = o; o += n; return r; };
    c.o_eta = take(3); c.o_nu = take(3); c.o_eta1 = take(3); c.o_eta2 = take(3); c.o_uprev = take(3);
    c.o_omp = take(6); c.o_cprev = take(15);
    c.o_wa1 = take(12 * c.Na); c.o_wa2 = take(c.Na * 3); c.o_wc1 = take(15 * c.Nc); c.o_wc2 = take(c.Nc);
    c.o_msq = take(6); c.o_miae = take(6); c.o_mmax = take(6); c.o_meff = take(2); c.o_mtv = take(2);
    c.o_muprev = take(3); c.o_alive = take(1); c.o_div = take(1); c.o_reason = take(1);
    c.o_dstate = take(6);
    c.o_act = take(6); c.o_msat = take(2); c.o_mtva = take(2); c.o_muaprev = take(3);
    c.n_vec = o;
}

// ------------------------------------------------------------------ plant (eq. 1, D1-D6)
// (eta_dot, nu_dot) as plant.py's _derivative_fast: tau = R^T U + tau_env (D4, D5), C(nu) nu (D2),
// D(nu) nu (D3 / eq. 52), nu_dot = M^-1 (tau - C nu - D nu).
// With an actuator (tb not null) the input is tb, a body-frame force held over the step (thrusters
// turn with the hull; LOOP step 2): tau = tb + the Gamma term of the frame.
template <typename T>
inline void derivative(const Ctx<T>& c, const vec<T>* eta, const vec<T>* nu, const vec<T>* U, const vec<T>* G,
                       vec<T>* ke, vec<T>* kn, const vec<T>* tb = nullptr) {
    typedef vec<T> V;
    V cs = splat<T>(0), sn = splat<T>(0);
    for (int l = 0; l < W<T>; ++l) { cs[l] = std::cos(eta[2][l]); sn[l] = std::sin(eta[2][l]); }
    const V u = nu[0], v = nu[1], r = nu[2];
    V tau[3];
    if (tb != nullptr) {           // body input tb + the frame's Gamma term (D5)
        if (c.frame == 0) {
            const V rg0 = cs * G[0] + sn * G[1], rg1 = cs * G[1] - sn * G[0], rg2 = G[2];
            for (int i = 0; i < 3; ++i)
                tau[i] = tb[i] + (rg0 * c.M[3 * i] + rg1 * c.M[3 * i + 1] + rg2 * c.M[3 * i + 2]);
        } else if (c.frame == 1) {
            tau[0] = tb[0] + (cs * G[0] + sn * G[1]); tau[1] = tb[1] + (cs * G[1] - sn * G[0]); tau[2] = tb[2] + G[2];
        } else {
            for (int i = 0; i < 3; ++i) tau[i] = tb[i] + G[i];
        }
    } else if (c.frame == 0) {     // paper-eq1: R^T U + M R^T Gamma
        const V ru0 = cs * U[0] + sn * U[1], ru1 = cs * U[1] - sn * U[0];
        const V rg0 = cs * G[0] + sn * G[1], rg1 = cs * G[1] - sn * G[0], rg2 = G[2];
        const V ru[3] = {ru0, ru1, U[2]};
        for (int i = 0; i < 3; ++i)
            tau[i] = ru[i] + (rg0 * c.M[3 * i] + rg1 * c.M[3 * i + 1] + rg2 * c.M[3 * i + 2]);
    } else if (c.frame == 1) {     // inertial-force: R^T (U + Gamma)
        const V x0 = U[0] + G[0], x1 = U[1] + G[1];
        tau[0] = cs * x0 + sn * x1; tau[1] = cs * x1 - sn * x0; tau[2] = U[2] + G[2];
    } else {                       // body-force: R^T U + Gamma
        tau[0] = (cs * U[0] + sn * U[1]) + G[0]; tau[1] = (cs * U[1] - sn * U[0]) + G[1]; tau[2] = U[2] + G[2];
    }
    const T* d = c.damp;
    const T m11 = c.M[0], m22 = c.M[4], m23 = c.M[5];
    const V a = m22 * v + m23 * r, b = m11 * u;                     // D2
    const V au = vabs(u), av = vabs(v), ar = vabs(r);
    const V d11u = (d[0] + d[1] * au + d[2] * u * u) * u;          // D3
    V dv[4];
    for (int i = 0; i < 4; ++i) dv[i] = d[3 * (i + 1)] + (av * d[3 * (i + 1) + 1] + ar * d[3 * (i + 1) + 2]);
    const V lat0 = dv[0] * v + dv[1] * r, lat1 = dv[2] * v + dv[3] * r;
    const V cd[3] = {d11u - a * r, b * r + lat0, a * u - b * v + lat1};
    const V f0 = tau[0] - cd[0], f1 = tau[1] - cd[1], f2 = tau[2] - cd[2];
    for (int i = 0; i < 3; ++i) kn[i] = f0 * c.Minv[3 * i] + f1 * c.Minv[3 * i + 1] + f2 * c.Minv[3 * i + 2];
    ke[0] = cs * u - sn * v; ke[1] = sn * u + cs * v; ke[2] = r;
}

// classical RK4 over one control step, U and Gamma held (D6), `substeps` steps of h / substeps
template <typename T>
inline void rk4(const Ctx<T>& c, vec<T>* eta, vec<T>* nu, const vec<T>* U, const vec<T>* G, const vec<T>* tb = nullptr) {
    typedef vec<T> V;
    const T dt = c.dt, half = c.half_dt, sixth = c.sixth_dt;
    for (int64_t sub = 0; sub < c.substeps; ++sub) {
        V k1e[3], k1n[3], k2e[3], k2n[3], k3e[3], k3n[3], k4e[3], k4n[3], te[3], tn[3];
        derivative(c, eta, nu, U, G, k1e, k1n, tb);
        for (int i = 0; i < 3; ++i) { te[i] = eta[i] + half * k1e[i]; tn[i] = nu[i] + half * k1n[i]; }
        derivative(c, te, tn, U, G, k2e, k2n, tb);
        for (int i = 0; i < 3; ++i) { te[i] = eta[i] + half * k2e[i]; tn[i] = nu[i] + half * k2n[i]; }
        derivative(c, te, tn, U, G, k3e, k3n, tb);
        for (int i = 0; i < 3; ++i) { te[i] = eta[i] + dt * k3e[i]; tn[i] = nu[i] + dt * k3n[i]; }
        derivative(c, te, tn, U, G, k4e, k4n, tb);
        for (int i = 0; i < 3; ++i) {
            eta[i] = eta[i] + sixth * (k1e[i] + 2.0 * (k2e[i] + k3e[i]) + k4e[i]);
            nu[i] = nu[i] + sixth * (k1n[i] + 2.0 * (k2n[i] + k3n[i]) + k4n[i]);
        }
    }
}

// ------------------------------------------------------------------ actuators (LOOP step 2)
// One lane at a time, in T, operation for operation as the Python models (acship/plant/actuators/
// limits.py, cybership2.py) compute each ship.  torch.minimum / maximum / clamp keep a NaN, so
// does clampv; sqrt of a non-positive value is 0 there (safe_sqrt), so it is here.
template <typename T> inline T clampv(T x, T lo, T hi) { return x < lo ? lo : (x > hi ? hi : x); }
template <typename T> inline T min_keep_nan(T x, T hi) { return x > hi ? hi : x; }
template <typename T> inline T ssqrt(T x) { return x > 0 ? std::sqrt(x) : T(0); }
template <typename T> inline T sgn(T x) { return x > 0 ? T(1) : (x < 0 ? T(-1) : (x == 0 ? T(0) : x)); }

// limits.py Limits.apply: saturation, rate limit, exact first-order lag per axis (Franklin, Powell and
// Workman, Digital Control of Dynamic Systems, Sec. 4.3.3).  st: r (3), x (3) in and out; rec: x.
// Returns the saturated flag (a bound or the rate limit cut the demand on some axis).
template <typename T> inline bool limits_apply(const ActParams<T>& a, T* st, const T* tau_d, T* tau, T* rec) {
    bool sat = false;
    for (int j = 0; j < 3; ++j) {
        const T cj = clampv(tau_d[j], -a.max[j], a.max[j]);
        const T step = a.rate_h[j];
        const T dc = cj - st[j];
        const T r = st[j] + clampv(dc, -step, step);
        sat = sat || std::fabs(tau_d[j]) > a.max[j] || std::fabs(dc) > step;
        const T dx = st[3 + j] - r;
        tau[j] = r + dx * a.lag_g[j];
        st[3 + j] = r + dx * a.lag_a[j];
        st[j] = r;
        rec[j] = st[3 + j];
    }
    return sat;
}

// cybership2.py: propeller thrust T(n, u) on its branch, its inverse, the bow thruster and its
// inverse, the slipstream at a rudder and the rudder lift and its inverse (Skjetne et al. 2004)
template <typename T> inline T cs2_thrust(const ActParams<T>& a, T n, T u) {
    const T an = std::fabs(n);
    const T hi = a.Tnn_p * an * n - a.Tnu_p * an * u;
    const T lo = a.Tnn_m * an * n - a.Tnu_m * an * u;
    T n_up = a.up_slope * u;
    n_up = n_up < 0 ? T(0) : n_up;
    T n_lo = a.lo_slope * u;
    n_lo = n_lo > 0 ? T(0) : n_lo;
    return n >= n_up ? hi : (n <= n_lo ? lo : T(0));
}
template <typename T> inline T cs2_speed(const ActParams<T>& a, T f, T u) {
    const T bp = a.Tnu_p * u, bm = a.Tnu_m * u;
    const T n_pos = (bp + ssqrt(bp * bp + a.four_nn_p * f)) / a.two_nn_p;
    const T n_neg = (bm - ssqrt(bm * bm - a.four_nn_m * f)) / a.two_nn_m;
    return f > 0 ? n_pos : (f < 0 ? n_neg : T(0));
}
template <typename T> inline T cs2_bow(const ActParams<T>& a, T n3) { return a.Tn3 * std::fabs(n3) * n3; }
template <typename T> inline T cs2_bow_speed(const ActParams<T>& a, T f) { return sgn(f) * ssqrt(std::fabs(f) / a.Tn3); }
template <typename T> inline T cs2_inflow(const ActParams<T>& a, T thrust, T u) {
    const T slip = u + a.k_u * (ssqrt(a.c_slip * thrust + u * u) - u);
    return u >= 0 ? slip : u;
}
template <typename T> inline T cs2_lift(const ActParams<T>& a, T delta, T ur) {
    const T q = std::fabs(ur) * ur;
    const T pos = (a.Ld[0] * delta - a.Ldd[0] * std::fabs(delta) * delta) * q;
    const T neg = (a.Ld[1] * delta - a.Ldd[1] * std::fabs(delta) * delta) * q;
    return ur >= 0 ? pos : neg;
}
template <typename T> inline T cs2_angle(const ActParams<T>& a, T L, T ur) {   // rudder_angle
    const T q = std::fabs(ur) * ur;
    const T safe = q == 0 ? T(1) : q;
    const T g = q == 0 ? T(0) : L / safe;
    T out[2];
    for (int s = 0; s < 2; ++s) {
        const T ga = min_keep_nan(std::fabs(g), a.g_star[s]);
        // rudder_angle: the discriminant as 4 L_dd (g_pk - |g|), exactly 0 at the lift peak (no a*b + c for a
        // fused multiply-add to round otherwise), and a lift within PEAK_RTOL of the largest gives delta*
        const T d = ga >= a.g_snap[s] ? a.d_star[s] : (a.Ld[s] - ssqrt(a.four_ldd[s] * (a.g_pk[s] - ga))) / a.two_ldd[s];
        out[s] = sgn(g) * min_keep_nan(d, a.d_star[s]);
    }
    return ur >= 0 ? out[0] : out[1];
}

// The allocation (CyberShip2Actuators.box and the 'pinv' branch of apply): the box lo <= f <= hi of
// f = [T1, T2, T3, L1, L2] at surge speed u and shaft speeds n (the rudders' slipstream), and
// f = clip(B_w^+ tau, lo, hi) (Fossen 2021 Sec. 11.2.2; pinv holds (B_w^+)^T row-major, (3, 5)).
template <typename T> inline void cs2_allocate(const ActParams<T>& a, T u, const T* n, const T* tau, T* f, T* lo,
                                               T* hi) {
    const T Tp = cs2_thrust(a, a.n_max, u), Tm = cs2_thrust(a, -a.n_max, u), T3 = a.T3_max;
    T Lmax[2];
    for (int i = 0; i < 2; ++i) {
        const T ur = cs2_inflow(a, cs2_thrust(a, n[i], u), u);
        Lmax[i] = ur >= 0 ? a.g_star[0] * ur * ur : a.g_star[1] * ur * ur;
    }
    const T l[5] = {Tm, Tm, -T3, -Lmax[0], -Lmax[1]}, h[5] = {Tp, Tp, T3, Lmax[0], Lmax[1]};
    for (int j = 0; j < 5; ++j) {
        const T x = tau[0] * a.pinv[j] + tau[1] * a.pinv[5 + j] + tau[2] * a.pinv[10 + j];
        lo[j] = l[j];
        hi[j] = h[j];
        f[j] = min_keep_nan(x < l[j] ? l[j] : x, h[j]);
    }
}

// CyberShip2Actuators.apply ('pinv'): allocate, invert each force to its command, the shaft-speed
// and angle rates and bounds, the forces the commands reached.  st: n (3), delta (2) in and out;
// rec: n (3), delta (2), f applied (5).  Returns the saturated flag (demand_met with rtol, atol).
template <typename T> inline bool cs2_apply(const ActParams<T>& a, T* st, const T* tau_d, T u, T* tau, T* rec) {
    T f[5], lo[5], hi[5];
    cs2_allocate(a, u, st, tau_d, f, lo, hi);
    const T ncmd[3] = {cs2_speed(a, f[0], u), cs2_speed(a, f[1], u), cs2_bow_speed(a, f[2])};
    const T nlim[3] = {a.n_max, a.n_max, a.n3_max};
    T n[3];
    for (int j = 0; j < 3; ++j) {
        T dn = ncmd[j] - st[j];
        if (a.n_rate_limited) dn = clampv(dn, -a.n_rate_h, a.n_rate_h);
        n[j] = clampv(st[j] + dn, -nlim[j], nlim[j]);
    }
    T fa[5];
    fa[0] = cs2_thrust(a, n[0], u);
    fa[1] = cs2_thrust(a, n[1], u);
    fa[2] = cs2_bow(a, n[2]);
    for (int i = 0; i < 2; ++i) {
        const T ur = cs2_inflow(a, fa[i], u);
        const T d_cmd = cs2_angle(a, f[3 + i], ur);
        const T d_old = st[3 + i];
        const T delta = clampv(d_old + clampv(d_cmd - d_old, -a.delta_step, a.delta_step), -a.delta_max, a.delta_max);
        fa[3 + i] = cs2_lift(a, delta, ur);
        st[3 + i] = delta;
    }
    bool sat = false;
    for (int i = 0; i < 3; ++i) {
        const T* b = a.Bc + 5 * i;
        tau[i] = fa[0] * b[0] + fa[1] * b[1] + fa[2] * b[2] + fa[3] * b[3] + fa[4] * b[4];
        sat = sat || !(std::fabs(tau[i] - tau_d[i]) <= a.atol + a.rtol * std::fabs(tau_d[i]));
    }
    for (int j = 0; j < 3; ++j) { st[j] = n[j]; rec[j] = n[j]; }
    rec[3] = st[3]; rec[4] = st[4];
    for (int j = 0; j < 5; ++j) rec[5 + j] = fa[j];
    return sat;
}

// The actuated input of control step k for the block's lanes (LOOP step 2): tau_dem = R(psi_k)^T U
// (D4, the true heading), the actuator's tau_app (held in the body frame over the step) and
// U_app = R(psi_k) tau_app; sat 1 where the actuator flagged the ship, rec its recorded commands.
// The actuator's state (limits: r, x; cybership2: n, delta) lives in the block at o_act.
template <typename T>
inline void actuate(const Ctx<T>& c, vec<T>* S, const vec<T>* eta, const vec<T>* nu, const vec<T>* U, vec<T>* tau_d,
                    vec<T>* tau_a, vec<T>* U_a, vec<T>& sat, vec<T>* rec) {
    for (int l = 0; l < W<T>; ++l) {
        const T cs = std::cos(eta[2][l]), sn = std::sin(eta[2][l]);
        const T td[3] = {cs * U[0][l] + sn * U[1][l], -sn * U[0][l] + cs * U[1][l], U[2][l]};
        T st[6], ta[3], rc[10] = {};
        for (int i = 0; i < 6; ++i) st[i] = S[c.o_act + i][l];
        const bool s = c.act == ACT_LIMITS ? limits_apply(c.ap, st, td, ta, rc) : cs2_apply(c.ap, st, td, nu[0][l], ta, rc);
        for (int i = 0; i < 6; ++i) S[c.o_act + i][l] = st[i];
        for (int j = 0; j < 3; ++j) { tau_d[j][l] = td[j]; tau_a[j][l] = ta[j]; }
        U_a[0][l] = cs * ta[0] - sn * ta[1];
        U_a[1][l] = sn * ta[0] + cs * ta[1];
        U_a[2][l] = ta[2];
        sat[l] = s ? T(1) : T(0);
        for (int i = 0; i < c.n_act_rec; ++i) rec[i][l] = rc[i];
    }
}

// ------------------------------------------------------------------ learner pieces
// D26 critic loop count (learning/fast.py closed_form_steps): the errors e_i = e_(i-1) a are
// formed one multiply at a time, as that function's cumprod forms them, and the count is the
// first n with e_n^2 / 2 <= tol, at most cap; en gets e_n.  Per lane, so a ship's count does not
// depend on its neighbours; the loop ends when every lane has stopped.
template <typename T> inline vec<T> closed_form_steps(vec<T> e0, vec<T> a, T tol, int64_t cap, vec<T>& en) {
    typedef vec<T> V;
    typedef ivec<T> I;
    V e = e0, n = splat<T>(0);
    I active = !(T(0.5) * e * e <= tol);                // NaN: never met, runs to the cap
    for (int64_t i = 0; i < cap && any(active); ++i) {
        e = active ? e * a : e;
        n = active ? n + T(1) : n;
        active = active & !(T(0.5) * e * e <= tol);
    }
    en = e;
    return n;
}

template <typename T> struct Lanes {
    int64_t ship[W<T>];   // ship whose inputs lane l reads (clones of the last ship pad a block)
    bool valid[W<T>];     // lane l is a real ship: its outputs are written
};

template <typename T>
inline void put3(T* out, int64_t row, int64_t B, const Lanes<T>& ln, const vec<T>* x, const vec<T>& alive) {
    if (row < 0) return;
    for (int l = 0; l < W<T>; ++l) {
        if (!ln.valid[l]) continue;
        T* p = out + (row * B + ln.ship[l]) * 3;
        const bool ok = alive[l] != 0;
        for (int j = 0; j < 3; ++j) p[j] = ok ? x[j][l] : NaN<T>;
    }
}

template <typename T>
inline void put1(T* out, int64_t row, int64_t B, const Lanes<T>& ln, const vec<T>& x, const vec<T>& alive) {
    if (row < 0) return;
    for (int l = 0; l < W<T>; ++l)
        if (ln.valid[l]) out[row * B + ln.ship[l]] = alive[l] != 0 ? x[l] : NaN<T>;
}

// output weights over time of the recorded ships: after this step's update
template <typename T>
void put_weights(const Ctx<T>& c, int64_t row, const Lanes<T>& ln, const vec<T>* S, const vec<T>& alive) {
    if (row < 0 || c.n_wships == 0) return;
    const vec<T>* wa2 = S + c.o_wa2;
    const vec<T>* wc2 = S + c.o_wc2;
    for (int l = 0; l < W<T>; ++l) {
        if (!ln.valid[l]) continue;
        const int64_t slot = c.wslot[ln.ship[l]];
        if (slot < 0) continue;
        const bool ok = alive[l] != 0;
        T* pa = c.Wa_t + (row * c.n_wships + slot) * c.Na * 3;
        for (int64_t i = 0; i < c.Na * 3; ++i) pa[i] = ok ? wa2[i][l] : NaN<T>;
        T* pc = c.Wc_t + (row * c.n_wships + slot) * c.Nc;
        for (int64_t j = 0; j < c.Nc; ++j) pc[j] = ok ? wc2[j][l] : NaN<T>;
    }
}

// final (or, for a diverged ship, frozen) output weights
template <typename T> void put_final_weights(const Ctx<T>& c, const Lanes<T>& ln, const vec<T>* S, int l) {
    if (!ln.valid[l] || c.kind != 1) return;
    const int64_t b = ln.ship[l];
    for (int64_t i = 0; i < c.Na * 3; ++i) c.Wa2[b * c.Na * 3 + i] = S[c.o_wa2 + i][l];
    for (int64_t j = 0; j < c.Nc; ++j) c.Wc2[b * c.Nc + j] = S[c.o_wc2 + j][l];
}

// D31 state sample k: sum e^2, trapezoidal IAE, max |e| per window (metrics.py MetricsAccumulator),
// summed in T as the accumulator sums in the run's dtype
template <typename T> inline void metrics_state(const Ctx<T>& c, vec<T>* S, int64_t k, const vec<T>* e) {
    for (int w = 0; w < 2; ++w) {
        if (w == 1 && k < c.k_after) break;
        const bool first = k == (w == 0 ? 0 : c.k_after);
        const T weight = (k == c.steps) ? (first ? T(0) : T(0.5) * c.h) : (first ? T(0.5) * c.h : c.h);
        for (int j = 0; j < 3; ++j) {
            const vec<T> a = vabs(e[j]);
            S[c.o_msq + 3 * w + j] += e[j] * e[j];
            S[c.o_miae + 3 * w + j] += a * weight;
            vec<T>& m = S[c.o_mmax + 3 * w + j];
            m = (a > m) ? a : m;
        }
    }
}

// D31 input sample k: effort h ||U||^2 and total variation ||U_k - U_(k-1)||
template <typename T> inline void metrics_input(const Ctx<T>& c, vec<T>* S, int64_t k, const vec<T>* U) {
    const vec<T> nrm2 = U[0] * U[0] + U[1] * U[1] + U[2] * U[2];
    vec<T> tv = splat<T>(0);
    if (k > 0) {
        const vec<T> d0 = U[0] - S[c.o_muprev], d1 = U[1] - S[c.o_muprev + 1], d2 = U[2] - S[c.o_muprev + 2];
        const vec<T> sq = d0 * d0 + d1 * d1 + d2 * d2;
        for (int l = 0; l < W<T>; ++l) tv[l] = std::sqrt(sq[l]);
    }
    for (int w = 0; w < 2; ++w) {
        if (w == 1 && k < c.k_after) break;
        S[c.o_meff + w] += c.h * nrm2;
        if (k > 0 && (w == 0 || k > c.k_after)) S[c.o_mtv + w] += tv;
    }
    for (int j = 0; j < 3; ++j) S[c.o_muprev + j] = U[j];
}

// With an actuator: saturated steps per window and the total variation ||U_app,k - U_app,(k-1)|| of
// the applied input (LOOP step 4), summed as metrics_input sums the demand's
template <typename T>
inline void metrics_applied(const Ctx<T>& c, vec<T>* S, int64_t k, const vec<T>* Ua, const vec<T>& sat) {
    vec<T> tv = splat<T>(0);
    if (k > 0) {
        const vec<T> d0 = Ua[0] - S[c.o_muaprev], d1 = Ua[1] - S[c.o_muaprev + 1], d2 = Ua[2] - S[c.o_muaprev + 2];
        const vec<T> sq = d0 * d0 + d1 * d1 + d2 * d2;
        for (int l = 0; l < W<T>; ++l) tv[l] = std::sqrt(sq[l]);
    }
    for (int w = 0; w < 2; ++w) {
        if (w == 1 && k < c.k_after) break;
        S[c.o_msat + w] += sat;
        if (k > 0 && (w == 0 || k > c.k_after)) S[c.o_mtva + w] += tv;
    }
    for (int j = 0; j < 3; ++j) S[c.o_muaprev + j] = Ua[j];
}

// n values per ship of a recorded step (the actuator's commands)
template <typename T>
inline void putn(T* out, int64_t row, int64_t B, int64_t n, const Lanes<T>& ln, const vec<T>* x, const vec<T>& alive) {
    if (row < 0 || out == nullptr) return;
    for (int l = 0; l < W<T>; ++l) {
        if (!ln.valid[l]) continue;
        T* p = out + (row * B + ln.ship[l]) * n;
        const bool ok = alive[l] != 0;
        for (int j = 0; j < n; ++j) p[j] = ok ? x[j][l] : NaN<T>;
    }
}

// ------------------------------------------------------------------ one block
template <typename T> void init_block(const Ctx<T>& c, const Lanes<T>& ln, vec<T>* S) {
    for (int64_t i = 0; i < c.n_vec; ++i) S[i] = splat<T>(0);
    for (int j = 0; j < 3; ++j) { S[c.o_eta + j] = splat(c.eta0[j]); S[c.o_nu + j] = splat(c.nu0[j]); }
    // D14: u_TDC(-h) = 0 (zeroed above); eta(-h) = eta(-2h) = eta(0) is set at k = 0
    if (c.kind == 1) {
        for (int l = 0; l < W<T>; ++l) {
            const int64_t b = ln.ship[l];
            for (int64_t i = 0; i < 12 * c.Na; ++i) S[c.o_wa1 + i][l] = c.Wa1[b * 12 * c.Na + i];
            for (int64_t i = 0; i < c.Na * 3; ++i) S[c.o_wa2 + i][l] = c.Wa2[b * c.Na * 3 + i];
            for (int64_t i = 0; i < 15 * c.Nc; ++i) S[c.o_wc1 + i][l] = c.Wc1[b * 15 * c.Nc + i];
            for (int64_t i = 0; i < c.Nc; ++i) S[c.o_wc2 + i][l] = c.Wc2[b * c.Nc + i];
        }
    }
    S[c.o_alive] = splat<T>(1);
    S[c.o_div] = splat((T)(c.steps + 1));   // exact: the kernel refuses float runs of 2^24 steps or more
}

// Per-step scratch of the learner, sized at run time (Na, Nc): one heap block per thread.
template <typename T> struct Scratch {
    typedef vec<T> V;
    V *h_a, *zq, *th, *phi, *wh, *wcu_half, *zq_half;
    void* mem = nullptr;
    bool alloc(int64_t Na, int64_t Nc) {
        const int64_t n = Na + 5 * Nc + 3 * Nc;
        mem = std::aligned_alloc(64, (size_t)((n * (int64_t)sizeof(V) + 63) / 64 * 64));
        if (!mem) return false;
        V* p = (V*)mem;
        h_a = p; p += Na; zq = p; p += Nc; th = p; p += Nc; phi = p; p += Nc; wh = p; p += Nc;
        zq_half = p; p += Nc; wcu_half = p;
        return true;
    }
    ~Scratch() { std::free(mem); }
};

// The AC part of one control step (D18, D22-D28; learner/fast.py FastHDPLearner.step), for the
// block's lanes.  In: q (12), omega (for fixed-pd).  Out: u_AC (3) and the recorded statistics.
template <typename T>
void learner_step(const Ctx<T>& c, vec<T>* S, Scratch<T>& sc, int64_t k, const vec<T>* q, const vec<T>* omega,
                  const vec<T>& alive, vec<T>* u, vec<T>& J_out, vec<T>& e_c_out, vec<T>& e_a_out, vec<T>& n_c_out,
                  vec<T>& n_a_out) {
    typedef vec<T> V;
    typedef ivec<T> I;
    const int64_t Na = c.Na, Nc = c.Nc;
    const V* Wa1 = S + c.o_wa1;
    V* Wa2 = S + c.o_wa2;
    const V* Wc1 = S + c.o_wc1;        // rows 0..11: q-part, rows 12..14: u-part (W_cu)
    const V* Wcu = Wc1 + 12 * Nc;
    V* w = S + c.o_wc2;
    const double rho_d = c.rho[k];
    const T rho = (T)rho_d;
    const T scale = c.scale;
    V* h_a = sc.h_a;
    V* zq = sc.zq;
    // eq. 41-42: actor hidden layer; q-part of the critic's pre-activation (fixed within the step)
    for (int64_t n = 0; n < Na; ++n) {
        V z = splat<T>(0);
        for (int i = 0; i < 12; ++i) z += q[i] * Wa1[i * Na + n];
        h_a[n] = vsigma(z);
    }
    for (int64_t j = 0; j < Nc; ++j) {
        V z = splat<T>(0);
        for (int i = 0; i < 12; ++i) z += q[i] * Wc1[i * Nc + j];
        zq[j] = z;
    }
    auto policy = [&](V* uu) {  // eq. 43-44, D17: u_AC = action_scale * sigma(W_a2^T h_a)
        for (int kk = 0; kk < 3; ++kk) {
            V g = splat<T>(0);
            for (int64_t n = 0; n < Na; ++n) g += h_a[n] * Wa2[n * 3 + kk];
            uu[kk] = scale * vsigma(g);
        }
    };
    if (c.actor == 0) {
        policy(u);
    } else {  // fixed-pd (ablation i, D20): u_AC = K (e + e_dot) per axis, q[6:] = omega(t)
        for (int kk = 0; kk < 3; ++kk) u[kk] = c.fixed_gain[kk] * (omega[2 * kk] + omega[2 * kk + 1]);
    }
    // D22 / eq. 24: r = reward_weight (q^T q + u^T u)
    V qq = splat<T>(0), uu2 = splat<T>(0);
    for (int i = 0; i < 12; ++i) qq += q[i] * q[i];
    for (int kk = 0; kk < 3; ++kk) uu2 += u[kk] * u[kk];
    const V rwd = c.reward_w * (qq + uu2);
    V* th = sc.th;
    auto critic_hidden = [&](const V* uu, V* out) {  // eq. 32-33 at c = [q; u]
        for (int64_t j = 0; j < Nc; ++j)
            out[j] = vsigma(zq[j] + (uu[0] * Wcu[j] + uu[1] * Wcu[Nc + j] + uu[2] * Wcu[2 * Nc + j]));
    };
    critic_hidden(u, th);                                   // th_now at c(t)
    n_c_out = splat<T>(0);
    e_c_out = splat<T>(0);
    const bool learn = c.learning != 0;
    // ---- critic loop, closed form (D23 hdp target held, D25, D26; fast.py): e_i = e0 a^i
    if (learn && k > 0 && c.nc_cap > 0) {
        const V* cprev = S + c.o_cprev;
        V* phi = sc.phi;
        for (int64_t j = 0; j < Nc; ++j) {
            V z = splat<T>(0);
            for (int i = 0; i < 15; ++i) z += cprev[i] * Wc1[i * Nc + j];
            phi[j] = vsigma(z);                             // frozen W_c1 (D21): fixed in the loop
        }
        V jn = splat<T>(0), jp = splat<T>(0), s = splat<T>(0);
        for (int64_t j = 0; j < Nc; ++j) { jn += th[j] * w[j]; jp += phi[j] * w[j]; s += phi[j] * phi[j]; }
        const V e0 = c.zeta * jn + rwd - jp;                // eq. 29
        const V a = (c.cstep == 0) ? 1.0 - rho * s / (c.nlms_eps + s) : 1.0 - rho * s;  // D25 nlms | plain
        V en;
        const V ncv = closed_form_steps(e0, a, c.tol_c, c.nc_cap, en);
        V coef = splat<T>(0);
        for (int l = 0; l < W<T>; ++l)
            coef[l] = s[l] > 0 ? (e0[l] - en[l]) / s[l] : T(0);   // w_n = w_0 + phi (e0 - e_n) / s
        // a diverged lane's weights are frozen: it learns nothing more
        coef = (alive != 0) ? coef : splat<T>(0);
        for (int64_t j = 0; j < Nc; ++j) w[j] += phi[j] * coef;
        n_c_out = ncv;
        e_c_out = e0;
    }
    // ---- actor loop (D24, D25, D26; fast.py _actor_loop): carries g2 = gamma / 2, per-ship stop
    n_a_out = splat<T>(0);
    bool have_ea = false;
    if (learn && c.actor == 0 && c.na_cap > 0) {
        const bool exact = c.agrad == 0, nlms = c.astep == 1;
        const T tol2 = T(2) * c.tol_a, eps = c.nlms_eps;
        const T cst = (T)(0.5 * c.scale_d * (exact ? 0.5 : 1.0) * (nlms ? 1.0 : -rho_d));
        V* wh = sc.wh;
        V* zq_half = sc.zq_half;
        V* wcu_half = sc.wcu_half;
        for (int64_t j = 0; j < Nc; ++j) {
            wh[j] = cst * w[j];
            zq_half[j] = 0.5 * zq[j];
            for (int kk = 0; kk < 3; ++kk) wcu_half[kk * Nc + j] = (T(0.5) * scale) * Wcu[kk * Nc + j];
        }
        V h_sq = splat<T>(0);
        for (int64_t n = 0; n < Na; ++n) h_sq += h_a[n] * h_a[n];
        const V hs = 0.5 * h_sq;                            // g2 moves by ||h||^2 d / 2
        V g2[3], total[3];
        for (int kk = 0; kk < 3; ++kk) {
            V g = splat<T>(0);
            for (int64_t n = 0; n < Na; ++n) g += h_a[n] * Wa2[n * 3 + kk];
            g2[kk] = 0.5 * g;
            total[kk] = splat<T>(0);
        }
        I active = alive != 0;                              // a diverged lane does not step (frozen)
        V nsteps = splat<T>(0), e0 = splat<T>(0);
        for (int64_t it = 0; it < c.na_cap; ++it) {
            V a[3];
            for (int kk = 0; kk < 3; ++kk) a[kk] = vtanh(g2[kk]);          // eq. 44
            for (int64_t j = 0; j < Nc; ++j)                                // eq. 32-33
                th[j] = vtanh(fmadd(a[2], wcu_half[2 * Nc + j], fmadd(a[1], wcu_half[Nc + j],
                                                                     fmadd(a[0], wcu_half[j], zq_half[j]))));
            V J0 = splat<T>(0), J1 = splat<T>(0);                          // eq. 34, two partial sums
            int64_t j = 0;
            for (; j + 1 < Nc; j += 2) { J0 = fmadd(th[j], w[j], J0); J1 = fmadd(th[j + 1], w[j + 1], J1); }
            if (j < Nc) J0 = fmadd(th[j], w[j], J0);
            const V J = J0 + J1;
            if (it == 0) e0 = J;                            // e_a = J - O_d, O_d = 0 (eq. 45)
            active = active & (J * J > tol2);               // E_a = J^2 / 2 > T_a (D26)
            if (!any(active)) break;                        // every lane stopped: nothing changes
            V g[3] = {splat<T>(0), splat<T>(0), splat<T>(0)};
            for (int64_t jj = 0; jj < Nc; ++jj) {           // W_c2^T alpha (eq. 48), constants in wh
                const V t = fnmadd(th[jj] * th[jj], wh[jj], wh[jj]);
                for (int kk = 0; kk < 3; ++kk) g[kk] = fmadd(t, Wcu[kk * Nc + jj], g[kk]);
            }
            if (exact)                                      // D24 exact: sigma'(gamma) kept
                for (int kk = 0; kk < 3; ++kk) g[kk] = g[kk] * (1.0 - a[kk] * a[kk]);
            V d[3];
            if (nlms) {                                     // D25: -rho J g / (eps + ||h||^2 ||g||^2)
                const V gg = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                const V den = eps + h_sq * gg;
                for (int kk = 0; kk < 3; ++kk) d[kk] = (-rho) * J * g[kk] / den;
            } else {                                        // D25 plain: -rho J g (rho in wh)
                for (int kk = 0; kk < 3; ++kk) d[kk] = J * g[kk];
            }
            for (int kk = 0; kk < 3; ++kk) {
                d[kk] = active ? d[kk] : splat<T>(0);
                g2[kk] = fmadd(hs, d[kk], g2[kk]);
                total[kk] = total[kk] + d[kk];
            }
            nsteps = nsteps + (active ? splat<T>(1) : splat<T>(0));
        }
        for (int64_t n = 0; n < Na; ++n)                     // dW_a2 = h_a total^T
            for (int kk = 0; kk < 3; ++kk) Wa2[n * 3 + kk] += h_a[n] * total[kk];
        n_a_out = nsteps;
        e_a_out = e0;
        have_ea = true;
        policy(u);                                          // u_AC with the updated actor (D27)
    }
    critic_hidden(u, th);
    V J = splat<T>(0);
    for (int64_t j = 0; j < Nc; ++j) J += th[j] * w[j];    // eq. 34
    J_out = J;
    if (!have_ea) e_a_out = J;
    V* cprev = S + c.o_cprev;                               // c(t) = [q(t); u_AC(t)] for the next step
    for (int i = 0; i < 12; ++i) cprev[i] = q[i];
    for (int kk = 0; kk < 3; ++kk) cprev[12 + kk] = u[kk];
}

// ship-row helpers for the inputs indexed by ship
template <typename T> inline void load_gt(const Ctx<T>& c, const Lanes<T>& ln, int64_t k, vec<T>* gt) {
    const T* base = c.g_tilde + k * c.gt_sk;
    for (int l = 0; l < W<T>; ++l)
        for (int j = 0; j < 3; ++j) gt[j][l] = base[ln.ship[l] * c.gt_sb + j];
}

// TDC at control step k (eq. 5-6, 17-18; D13-D15; control/tdc.py TDCController.tdc): the
// tracking errors e, e_dot and u_TDC from eta(t), nu(t), the histories eta(t-h), eta(t-2h), u_prev
// and the reference at t_k (ed, edd, eddd: eta_d, eta_d_dot, eta_d_ddot, 3 values each).
// The reference is one value for every lane (R = T, a run: every ship at step k) or one per lane
// (R = vec<T>, the vector env: each ship at its own step).
template <typename T, typename R>
inline void tdc_law(const Ctx<T>& c, bool first, const vec<T>* eta, const vec<T>* nu, vec<T>* eta1, vec<T>* eta2,
                    const vec<T>* uprev, const R* ed, const R* edd, const R* eddd, vec<T>* e, vec<T>* e_dot,
                    vec<T>* u_tdc) {
    typedef vec<T> V;
    if (first)  // D14: missing past samples equal eta(0)
        for (int j = 0; j < 3; ++j) { eta1[j] = eta[j]; eta2[j] = eta[j]; }
    V eta_dot[3];
    if (c.velocity == 1) {   // D13 measured: eta_dot = R(psi) nu (the truth observer's nu)
        V cs = splat<T>(0), sn = splat<T>(0);
        for (int l = 0; l < W<T>; ++l) { cs[l] = std::cos(eta[2][l]); sn[l] = std::sin(eta[2][l]); }
        eta_dot[0] = cs * nu[0] - sn * nu[1]; eta_dot[1] = sn * nu[0] + cs * nu[1]; eta_dot[2] = nu[2];
    } else {                 // D13 difference: backward difference of eta
        for (int j = 0; j < 3; ++j) eta_dot[j] = (eta[j] - eta1[j]) / c.h;
    }
    for (int j = 0; j < 3; ++j) e[j] = ed[j] - eta[j];            // eq. 5
    for (int l = 0; l < W<T>; ++l) e[2][l] = wrap(e[2][l]);       // D15
    for (int j = 0; j < 3; ++j) e_dot[j] = edd[j] - eta_dot[j];    // eq. 6
    for (int j = 0; j < 3; ++j) {
        const V edd_prev = (eta[j] - 2.0 * eta1[j] + eta2[j]) / c.h2;                   // eq. 18
        u_tdc[j] = uprev[j] - c.mbar[j] * edd_prev
                   + c.mbar[j] * (eddd[j] + c.kd[j] * e_dot[j] + c.kp[j] * e[j]);       // eq. 17
    }
}

// D16 (TDCController.commit): the TDE recursion remembers the controller's own u_TDC or the
// applied U; the position histories advance.
template <typename T>
inline void tdc_commit(const Ctx<T>& c, const vec<T>* eta, const vec<T>* u_tdc, const vec<T>* U, vec<T>* uprev,
                       vec<T>* eta1, vec<T>* eta2) {
    // TDC alone applies its own u_TDC unless an actuator stands between (then U is U_app)
    const bool own = c.tde == 0 || (c.kind == 0 && c.act == ACT_IDEAL);
    for (int j = 0; j < 3; ++j) {
        uprev[j] = own ? u_tdc[j] : U[j];
        eta2[j] = eta1[j];
        eta1[j] = eta[j];
    }
}

// The held Gamma_k = Gamma_tilde_k + deterministic_scale Gamma_bar(nu_k, t_k) inside an eq. 53
// window, else Gamma_tilde_k (eq. 3, 4, 53; D7, D8; plant/disturbance.py Disturbance.__call__).
template <typename T>
inline void held_gamma(const Ctx<T>& c, int64_t k, const vec<T>* nu, const vec<T>* gt, vec<T>* G) {
    typedef vec<T> V;
    if (c.det_mask[k] && c.det_scale > 0) {
        const T st = T(0.01) * std::sin((T)((double)k * c.h_d));   // t_k = k h, rounded to T
        const V uu = nu[0], vv = nu[1], rr = nu[2];
        const V det[3] = {T(0.1) * (vv * vv * vv) + T(0.06) * uu + st, uu * rr + T(0.1) * uu + st,
                          T(0.4) * uu * rr + vv * vv + st};             // eq. 53 (D7)
        for (int j = 0; j < 3; ++j) G[j] = gt[j] + c.det_scale * det[j];
    } else {
        for (int j = 0; j < 3; ++j) G[j] = gt[j];
    }
}

// Divergence of lane l after a plant step (the runner's test): 1 when a component of [eta, nu] is
// not finite, 2 when one is beyond sim.position_bound (eta) or sim.velocity_bound (nu), else 0.
template <typename T> inline int divergence(const Ctx<T>& c, const vec<T>* en, const vec<T>* nn, int l) {
    bool finite = true, big = false;
    for (int j = 0; j < 3; ++j) {
        finite = finite && std::isfinite(en[j][l]) && std::isfinite(nn[j][l]);
        big = big || std::fabs(en[j][l]) > c.pos_b || std::fabs(nn[j][l]) > c.vel_b;
    }
    return !finite ? 1 : (big ? 2 : 0);
}

template <typename T> void run_block(const Ctx<T>& c, int64_t blk, vec<T>* S, Scratch<T>& sc) {
    typedef vec<T> V;
    Lanes<T> ln;
    for (int l = 0; l < W<T>; ++l) {
        const int64_t b = blk * W<T> + l;
        ln.valid[l] = b < c.B;
        ln.ship[l] = std::min(b, c.B - 1);
    }
    if (c.k0 == 0) init_block(c, ln, S);
    const int64_t B = c.B;
    V* eta = S + c.o_eta;
    V* nu = S + c.o_nu;
    V* eta1 = S + c.o_eta1;
    V* eta2 = S + c.o_eta2;
    V* uprev = S + c.o_uprev;
    V* omp = S + c.o_omp;
    V& alive = S[c.o_alive];
    V& divs = S[c.o_div];
    V& reason = S[c.o_reason];
    const V nanv = splat(NaN<T>);
    int64_t k = c.k0;
    for (; k < c.k1; ++k) {
        bool any_alive = false;
        for (int l = 0; l < W<T>; ++l) any_alive |= alive[l] != 0;
        if (!any_alive) break;
        const int64_t srow = c.state_pos[k], urow = c.step_pos[k];
        put3(c.eta_o, srow, B, ln, eta, alive);
        put3(c.nu_o, srow, B, ln, nu, alive);
        // ---- TDC (eq. 17-18; D13-D16; control/tdc.py)
        V e[3], e_dot[3], u_tdc[3];
        tdc_law(c, k == 0, eta, nu, eta1, eta2, uprev, c.eta_d + 3 * k, c.eta_d_dot + 3 * k,
                c.eta_d_ddot + 3 * k, e, e_dot, u_tdc);
        metrics_state(c, S, k, e);
        V U[3];
        if (c.kind == 1) {
            // ---- AC-TDC: D18 q = [omega(t-h); omega(t)], omega = [e_x, e_x', e_y, e_y', e_psi, e_psi']
            V omega[6], q[12];
            for (int j = 0; j < 3; ++j) { omega[2 * j] = e[j]; omega[2 * j + 1] = e_dot[j]; }
            if (k == 0) for (int i = 0; i < 6; ++i) omp[i] = omega[i];   // omega(-h) = omega(0)
            for (int i = 0; i < 6; ++i) { q[i] = omp[i]; q[6 + i] = omega[i]; }
            V u_ac[3], J, e_c, e_a, n_c, n_a;
            learner_step(c, S, sc, k, q, omega, alive, u_ac, J, e_c, e_a, n_c, n_a);
            for (int j = 0; j < 3; ++j) U[j] = u_tdc[j] + c.gain[j] * u_ac[j];   // eq. 23, D17
            for (int i = 0; i < 6; ++i) omp[i] = omega[i];
            put3(c.uac_o, urow, B, ln, u_ac, alive);
            put1(c.J_o, urow, B, ln, J, alive);
            put1(c.ec_o, urow, B, ln, e_c, alive);
            put1(c.ea_o, urow, B, ln, e_a, alive);
            put1(c.nc_o, urow, B, ln, n_c, alive);
            put1(c.na_o, urow, B, ln, n_a, alive);
            put1(c.rhoc_o, urow, B, ln, splat((T)c.rho[k]), alive);
            put1(c.rhoa_o, urow, B, ln, splat((T)c.rho[k]), alive);
            put_weights(c, urow, ln, S, alive);
        } else {
            for (int j = 0; j < 3; ++j) U[j] = u_tdc[j];
        }
        // ---- the actuator (LOOP step 2): tau_dem = R^T U, tau_app held in the body frame, and the
        // controller told U_app = R tau_app (D16 'applied')
        const bool actuated = c.act != ACT_IDEAL;
        V tau_d[3], tau_a[3], U_a[3], sat = splat<T>(0), arec[10];
        if (actuated) actuate(c, S, eta, nu, U, tau_d, tau_a, U_a, sat, arec);
        tdc_commit(c, eta, u_tdc, actuated ? U_a : U, uprev, eta1, eta2);
        // ---- disturbance, evaluated once at t_k from nu_k and held (eq. 3, 4, 53; D6-D8)
        V gt[3] = {splat<T>(0), splat<T>(0), splat<T>(0)}, G[3];
        load_gt(c, ln, k, gt);
        held_gamma(c, k, nu, gt, G);
        metrics_input(c, S, k, U);
        put3(c.U_o, urow, B, ln, U, alive);
        put3(c.gam_o, urow, B, ln, G, alive);
        put3(c.gt_o, urow, B, ln, gt, alive);
        put3(c.utdc_o, urow, B, ln, u_tdc, alive);
        if (actuated) {
            metrics_applied(c, S, k, U_a, sat);
            put3(c.taud_o, urow, B, ln, tau_d, alive);
            put3(c.taua_o, urow, B, ln, tau_a, alive);
            put3(c.uapp_o, urow, B, ln, U_a, alive);
            put1(c.sat_o, urow, B, ln, sat, alive);
            putn(c.actrec_o, urow, B, c.n_act_rec, ln, arec, alive);
        }
        // ---- plant (D6) and divergence: non-finite or beyond the bounds -> frozen
        V en[3] = {eta[0], eta[1], eta[2]}, nn[3] = {nu[0], nu[1], nu[2]};
        rk4(c, en, nn, U, G, actuated ? tau_a : nullptr);
        for (int l = 0; l < W<T>; ++l) {
            if (alive[l] == 0) continue;
            const int why = divergence(c, en, nn, l);
            if (why != 0) {
                alive[l] = 0;
                divs[l] = (T)(k + 1);
                reason[l] = (T)why;
                for (int j = 0; j < 3; ++j) {   // the state that crossed, for the reason
                    S[c.o_dstate + j][l] = en[j][l];
                    S[c.o_dstate + 3 + j][l] = nn[j][l];
                }
                put_final_weights(c, ln, S, l);   // the weights it had when it diverged
            } else {
                for (int j = 0; j < 3; ++j) { eta[j][l] = en[j][l]; nu[j][l] = nn[j][l]; }
            }
        }
    }
    // every ship of the block diverged: its remaining rows are NaN (the runner's convention)
    for (; k < c.k1; ++k) {
        const int64_t srow = c.state_pos[k], urow = c.step_pos[k];
        put3(c.eta_o, srow, B, ln, eta, alive);
        put3(c.nu_o, srow, B, ln, nu, alive);
        put3(c.U_o, urow, B, ln, eta, alive);
        put3(c.gam_o, urow, B, ln, eta, alive);
        put3(c.gt_o, urow, B, ln, eta, alive);
        put3(c.utdc_o, urow, B, ln, eta, alive);
        if (c.act != ACT_IDEAL) {
            V nan10[10];
            for (int i = 0; i < 10; ++i) nan10[i] = nanv;
            put3(c.taud_o, urow, B, ln, eta, alive);
            put3(c.taua_o, urow, B, ln, eta, alive);
            put3(c.uapp_o, urow, B, ln, eta, alive);
            put1(c.sat_o, urow, B, ln, nanv, alive);
            putn(c.actrec_o, urow, B, c.n_act_rec, ln, nan10, alive);
        }
        if (c.kind == 1) {
            put3(c.uac_o, urow, B, ln, eta, alive);
            for (T* o : {c.J_o, c.ec_o, c.ea_o, c.nc_o, c.na_o, c.rhoc_o, c.rhoa_o}) put1(o, urow, B, ln, nanv, alive);
            put_weights(c, urow, ln, S, alive);
        }
    }
    if (c.k1 == c.steps) {  // the final state t_T: recorded, and its D31 sample
        const int64_t srow = c.state_pos[c.steps];
        put3(c.eta_o, srow, B, ln, eta, alive);
        put3(c.nu_o, srow, B, ln, nu, alive);
        V e[3];
        const T* ed = c.eta_d + 3 * c.steps;
        for (int j = 0; j < 3; ++j) e[j] = ed[j] - eta[j];
        for (int l = 0; l < W<T>; ++l) e[2][l] = wrap(e[2][l]);
        metrics_state(c, S, c.steps, e);
    }
    for (int l = 0; l < W<T>; ++l) {
        if (!ln.valid[l]) continue;
        const int64_t b = ln.ship[l];
        if (alive[l] != 0) put_final_weights(c, ln, S, l);
        T* m = c.metrics + b * 2 * M_PER_WINDOW;
        for (int w = 0; w < 2; ++w) {
            for (int j = 0; j < 3; ++j) {
                m[w * M_PER_WINDOW + M_SQ + j] = S[c.o_msq + 3 * w + j][l];
                m[w * M_PER_WINDOW + M_IAE + j] = S[c.o_miae + 3 * w + j][l];
                m[w * M_PER_WINDOW + M_MAX + j] = S[c.o_mmax + 3 * w + j][l];
            }
            m[w * M_PER_WINDOW + M_EFFORT] = S[c.o_meff + w][l];
            m[w * M_PER_WINDOW + M_TV] = S[c.o_mtv + w][l];
            m[w * M_PER_WINDOW + M_SAT] = S[c.o_msat + w][l];
            m[w * M_PER_WINDOW + M_TV_APPLIED] = S[c.o_mtva + w][l];
        }
        c.div_o[b] = (int64_t)divs[l];
        c.reason_o[b] = (int64_t)reason[l];
        for (int j = 0; j < 6; ++j) c.divstate_o[6 * b + j] = S[c.o_dstate + j][l];
    }
}

template <typename T> int64_t block_size(int64_t Na, int64_t Nc) {   // values of T per block
    Ctx<T> c{};
    c.Na = Na; c.Nc = Nc;
    layout(c);
    return c.n_vec * W<T>;
}

// threads when the caller asks for 0: OpenMP's default (OMP_NUM_THREADS, else the CPUs); without
// OpenMP, OMP_NUM_THREADS too, else the hardware's thread count
inline int64_t default_threads() {
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    const char* env = std::getenv("OMP_NUM_THREADS");
    const long n = env ? std::strtol(env, nullptr, 10) : 0;
    if (n > 0) return n;
    return std::max<int64_t>(1, (int64_t)std::thread::hardware_concurrency());
#endif
}

// The actuator's parameters (D_ACT_*, D_CS2_*) for control step h, as limits.py and cybership2.py
// form them: the lag's exp(-h / T_i) and (T_i / h)(1 - a) (T_i = 0: no lag, both 0), the rate steps
// rate h, the lift peaks of _lift_peak, each in double, then rounded to T.
template <typename T> void unpack_actuator(ActParams<T>& a, double h, const double* dp) {
    for (int j = 0; j < 3; ++j) {
        const double tc = dp[D_ACT_TC + j];
        const double ea = tc > 0 ? std::exp(-h / tc) : 0.0;
        a.max[j] = (T)dp[D_ACT_MAX + j];
        a.rate_h[j] = (T)(dp[D_ACT_RATE + j] * h);
        a.lag_a[j] = (T)ea;
        a.lag_g[j] = (T)(tc > 0 ? (tc / h) * (1.0 - ea) : 0.0);
    }
    const double* th = dp + D_CS2_THRUST;
    a.Tnn_p = (T)th[0]; a.Tnu_p = (T)th[1]; a.Tnn_m = (T)th[2]; a.Tnu_m = (T)th[3]; a.Tn3 = (T)th[4];
    const bool cs2 = th[0] > 0 && th[2] > 0;     // zero for the other kinds: nothing divides by them
    a.up_slope = (T)(cs2 ? th[1] / th[0] : 0.0); a.lo_slope = (T)(cs2 ? th[3] / th[2] : 0.0);
    a.four_nn_p = (T)(4.0 * th[0]); a.four_nn_m = (T)(4.0 * th[2]);
    a.two_nn_p = (T)(2.0 * th[0]); a.two_nn_m = (T)(2.0 * th[2]);
    const double* bd = dp + D_CS2_BOUNDS;
    const double dmax = bd[3];
    for (int s = 0; s < 2; ++s) {                 // s = 0: u_rud >= 0 (L+), 1: u_rud < 0 (L-)
        const double Ld = dp[D_CS2_LIFT + 2 * s], Ldd = dp[D_CS2_LIFT + 2 * s + 1];
        const double peak = Ldd > 0 ? Ld / (2.0 * Ldd) : 0.0;
        const double d = std::min(dmax, peak), g_pk = Ld * Ld / (4.0 * Ldd);
        a.Ld[s] = (T)Ld; a.Ldd[s] = (T)Ldd; a.four_ldd[s] = (T)(4.0 * Ldd); a.two_ldd[s] = (T)(2.0 * Ldd);
        // _lift_peak: at the peak g* is g_pk itself (rudder_angle's root reaches delta* there continuously)
        const double g_star = peak <= dmax ? g_pk : Ld * d - Ldd * d * d;
        a.g_pk[s] = (T)g_pk; a.d_star[s] = (T)d; a.g_star[s] = (T)g_star;
        a.g_snap[s] = (T)(g_star * (1.0 - 1e-14));   // PEAK_RTOL of acship/plant/actuators/cybership2.py
    }
    a.k_u = (T)dp[D_CS2_SLIP]; a.c_slip = (T)dp[D_CS2_SLIP + 1];
    a.n_max = (T)bd[0]; a.n3_max = (T)bd[1];
    a.n_rate_limited = std::isfinite(bd[2]);
    a.n_rate_h = (T)(bd[2] * h);
    a.delta_max = (T)dmax; a.delta_step = (T)(bd[4] * h);
    a.T3_max = (T)(th[4] * (bd[1] * bd[1]));
    for (int i = 0; i < 15; ++i) { a.Bc[i] = (T)dp[D_CS2_BC + i]; a.pinv[i] = (T)dp[D_CS2_PINV + i]; }
    a.rtol = (T)dp[D_CS2_TOL]; a.atol = (T)dp[D_CS2_TOL + 1];
}

// The integer and float parameters (IParam, DParam) into the context; T values rounded once.
template <typename T> void unpack_params(Ctx<T>& c, const int64_t* ip, const double* dp) {
    c.B = ip[I_B]; c.steps = ip[I_T]; c.k0 = ip[I_K0]; c.k1 = ip[I_K1]; c.Na = ip[I_NA]; c.Nc = ip[I_NC];
    c.kind = ip[I_KIND]; c.velocity = ip[I_VELOCITY]; c.tde = ip[I_TDE]; c.frame = ip[I_FRAME];
    c.actor = ip[I_ACTOR]; c.cstep = ip[I_CSTEP]; c.astep = ip[I_ASTEP]; c.agrad = ip[I_AGRAD];
    c.learning = ip[I_LEARNING]; c.substeps = ip[I_SUBSTEPS]; c.threads = ip[I_THREADS];
    c.nc_cap = ip[I_NC_CAP]; c.na_cap = ip[I_NA_CAP]; c.k_after = ip[I_K_AFTER]; c.n_wships = ip[I_N_WSHIPS];
    c.gt_sk = ip[I_GT_STRIDE_K]; c.gt_sb = ip[I_GT_STRIDE_B];
    c.act = ip[I_ACTUATOR]; c.n_act_rec = ip[I_N_ACT_REC]; c.env_mode = ip[I_ENV_MODE]; c.env_frame = ip[I_ENV_FRAME];
    c.scale_direct = (T)dp[D_SCALE_DIRECT];
    c.h = (T)dp[D_H]; c.pos_b = (T)dp[D_POS_BOUND]; c.vel_b = (T)dp[D_VEL_BOUND];
    for (int j = 0; j < 3; ++j) {
        c.mbar[j] = (T)dp[D_MBAR + j]; c.kp[j] = (T)dp[D_KP + j]; c.kd[j] = (T)dp[D_KD + j];
        c.gain[j] = (T)dp[D_GAIN + j]; c.fixed_gain[j] = (T)dp[D_FIXED_GAIN + j];
        c.eta0[j] = (T)dp[D_ETA0 + j]; c.nu0[j] = (T)dp[D_NU0 + j];
    }
    for (int i = 0; i < 9; ++i) { c.M[i] = (T)dp[D_M + i]; c.Minv[i] = (T)dp[D_MINV + i]; }
    for (int i = 0; i < 15; ++i) c.damp[i] = (T)dp[D_DAMP + i];
    c.scale = (T)dp[D_SCALE]; c.nlms_eps = (T)dp[D_NLMS_EPS]; c.tol_c = (T)dp[D_TOL_C]; c.tol_a = (T)dp[D_TOL_A];
    c.zeta = (T)dp[D_ZETA]; c.reward_w = (T)dp[D_REWARD_W]; c.det_scale = (T)dp[D_DET_SCALE];
    const double h = dp[D_H], dt = h / (double)c.substeps;
    c.h_d = h; c.scale_d = dp[D_SCALE];
    c.h2 = (T)(h * h); c.dt = (T)dt; c.half_dt = (T)(0.5 * dt); c.sixth_dt = (T)(dt / 6.0);
    unpack_actuator(c.ap, h, dp);
}

// Run control steps [k0, k1) of an episode for every ship.  Returns 0, or a negative code:
// -1 bad sizes (also a float run of 2^24 steps or more: float lanes hold the step counts),
// -2 out of memory.
template <typename T> int run(const int64_t* ip, const double* dp, void* const* pp) {
    Ctx<T> c{};
    unpack_params(c, ip, dp);
    // step counts are carried in T lanes (the divergence step, the inner steps): exact below 2^24 in float
    const int64_t max_steps = sizeof(T) < sizeof(double) ? (int64_t)1 << 24 : (int64_t)1 << 53;
    if (c.B < 1 || c.steps < 1 || c.k0 < 0 || c.k1 > c.steps || c.k0 > c.k1 || c.Na < 1 || c.Nc < 1
        || c.substeps < 1 || c.steps >= max_steps || c.nc_cap >= max_steps || c.na_cap >= max_steps
        || c.act < ACT_IDEAL || c.act > ACT_CS2 || c.n_act_rec < 0 || c.n_act_rec > 10)
        return -1;
    c.eta_d = (const T*)pp[P_ETA_D]; c.eta_d_dot = (const T*)pp[P_ETA_D_DOT];
    c.eta_d_ddot = (const T*)pp[P_ETA_D_DDOT]; c.g_tilde = (const T*)pp[P_G_TILDE];
    c.det_mask = (const uint8_t*)pp[P_DET_MASK]; c.rho = (const double*)pp[P_RHO];
    c.state_pos = (const int64_t*)pp[P_STATE_POS]; c.step_pos = (const int64_t*)pp[P_STEP_POS];
    c.Wa1 = (const T*)pp[P_WA1]; c.Wa2 = (T*)pp[P_WA2]; c.Wc1 = (const T*)pp[P_WC1];
    c.Wc2 = (T*)pp[P_WC2]; c.wslot = (const int64_t*)pp[P_WSLOT];
    c.Wa_t = (T*)pp[P_WA_T]; c.Wc_t = (T*)pp[P_WC_T];
    c.eta_o = (T*)pp[P_ETA]; c.nu_o = (T*)pp[P_NU]; c.U_o = (T*)pp[P_U];
    c.gam_o = (T*)pp[P_GAMMA]; c.gt_o = (T*)pp[P_GAMMA_TILDE]; c.utdc_o = (T*)pp[P_U_TDC];
    c.uac_o = (T*)pp[P_U_AC]; c.J_o = (T*)pp[P_J]; c.ec_o = (T*)pp[P_E_C];
    c.ea_o = (T*)pp[P_E_A]; c.nc_o = (T*)pp[P_N_C]; c.na_o = (T*)pp[P_N_A];
    c.rhoc_o = (T*)pp[P_RHO_C]; c.rhoa_o = (T*)pp[P_RHO_A]; c.metrics = (T*)pp[P_METRICS];
    c.div_o = (int64_t*)pp[P_DIV_STEP]; c.reason_o = (int64_t*)pp[P_REASON];
    c.divstate_o = (T*)pp[P_DIV_STATE]; c.blob = (T*)pp[P_BLOB];
    c.taud_o = (T*)pp[P_TAU_DEMAND]; c.taua_o = (T*)pp[P_TAU_APPLIED]; c.sat_o = (T*)pp[P_SATURATED];
    c.actrec_o = (T*)pp[P_ACT_REC]; c.uapp_o = (T*)pp[P_U_APPLIED];
    if (c.act != ACT_IDEAL && (!c.taud_o || !c.taua_o || !c.sat_o || !c.uapp_o)) return -1;
    layout(c);
    const int64_t n_blocks = (c.B + W<T> - 1) / W<T>;
    const int64_t stride = c.n_vec * W<T>;
    // one worker: its own aligned state buffer and scratch, then blocks from next_block() until
    // it returns n_blocks or more; every block runs whole chunks in one thread
    std::atomic<int> status{0};
    auto worker = [&](auto next_block) {
        Scratch<T> sc;
        vec<T>* S = (vec<T>*)std::aligned_alloc(64, (size_t)(c.n_vec * (int64_t)sizeof(vec<T>)));
        const bool ok = S != nullptr && sc.alloc(c.Na, c.Nc);
        if (!ok) status.store(-2);
        for (int64_t blk = next_block(); blk < n_blocks; blk = next_block()) {
            if (!ok) continue;
            T* src = c.blob + blk * stride;
            std::memcpy((void*)S, src, (size_t)stride * sizeof(T));
            run_block(c, blk, S, sc);
            std::memcpy(src, (const void*)S, (size_t)stride * sizeof(T));
        }
        std::free(S);
    };
    const int nt = (int)std::max<int64_t>(1, std::min<int64_t>(c.threads > 0 ? c.threads : default_threads(),
                                                                n_blocks));
    std::atomic<int64_t> counter{0};   // blocks handed out one at a time, as schedule(dynamic, 1)
    auto next = [&counter]() { return counter.fetch_add(1); };
#ifdef _OPENMP
#pragma omp parallel num_threads(nt)
    worker(next);
#else
    // no OpenMP: std::thread over the blocks (the calling thread is one of the nt); a thread that
    // cannot be started leaves its share to the others
    std::vector<std::thread> pool;
    for (int i = 1; i < nt; ++i) {
        try {
            pool.emplace_back([&]() { worker(next); });
        } catch (...) {
            break;
        }
    }
    worker(next);
    for (auto& th : pool) th.join();
#endif
    return status.load();
}

// ------------------------------------------------------------------ the vector env's control step
// One control step of the Gymnasium vector env's B ships (acship/rl/core.py ShipBatch.step), each at
// its own step k_i of its own episode, the per-ship state in the caller's arrays (EParam):
//   a      <- 0 where not finite (the env terminates that ship)
//   a      <- R(psi) a                              (action_frame = body)
//   U       = u_TDC + G (action_scale a)             residual (eq. 23, D17)
//           = action_scale_direct a                  direct (D4)
//   D16:    u_prev <- u_TDC (own) or U (applied); eta(t-2h) <- eta(t-h) <- eta
//   Gamma   at t_(k_i) from nu, noise row min(k_i, T - 1) (eq. 3, 4, 53; D6-D8)
//   RK4 of eq. 1 (D6); a ship whose state crossed (divergence) or whose action was not finite keeps
//   its state, and bad_out = 1
//   TDC at the new state and k_i + 1 (reference row min(k_i + 1, T)): u_TDC, e, e_dot for the next
//   observation (eq. 5, 6, 17, 18; D13, D15).
// Returns 0, or -1 bad sizes.
template <typename T> int env_step(const int64_t* ip, const double* dp, void* const* pp) {
    typedef vec<T> V;
    Ctx<T> c{};
    unpack_params(c, ip, dp);
    if (c.B < 1 || c.steps < 1 || c.substeps < 1 || c.env_mode < 0 || c.env_mode > 1) return -1;
    const bool actuated = c.act != ACT_IDEAL;
    if (c.act < ACT_IDEAL || c.act > ACT_CS2 || c.n_act_rec < 0 || c.n_act_rec > 10) return -1;
    for (int i = 0; i < E_COUNT; ++i)
        if (pp[i] == nullptr && (actuated || (i != E_ACT_STATE && i != E_ACT_STATE_OUT))) return -1;
    c.o_act = 0;                                 // the actuator's state: a block of 6 vectors below
    const T* act_in = (const T*)pp[E_ACT_STATE];
    T* act_out = (T*)pp[E_ACT_STATE_OUT];
    const T* eta_d = (const T*)pp[E_ETA_D];
    const T* eta_d_dot = (const T*)pp[E_ETA_D_DOT];
    const T* eta_d_ddot = (const T*)pp[E_ETA_D_DDOT];
    c.g_tilde = (const T*)pp[E_G_TILDE];
    c.det_mask = (const uint8_t*)pp[E_DET_MASK];
    const int64_t* kk = (const int64_t*)pp[E_K];
    const T* in[7] = {(const T*)pp[E_ACTION], (const T*)pp[E_ETA], (const T*)pp[E_NU], (const T*)pp[E_ETA1],
                      (const T*)pp[E_ETA2], (const T*)pp[E_UPREV], (const T*)pp[E_UTDC]};
    T* outp[10] = {(T*)pp[E_ETA_OUT], (T*)pp[E_NU_OUT], (T*)pp[E_ETA1_OUT], (T*)pp[E_ETA2_OUT],
                   (T*)pp[E_UPREV_OUT], (T*)pp[E_U_OUT], (T*)pp[E_UTDC_OUT], (T*)pp[E_E_OUT],
                   (T*)pp[E_EDOT_OUT], (T*)pp[E_ACTION_OUT]};
    uint8_t* bad_o = (uint8_t*)pp[E_BAD_OUT];
    const int64_t B = c.B, T_ = c.steps;
    for (int64_t i0 = 0; i0 < B; i0 += W<T>) {
        int64_t ship[W<T>], k[W<T>];
        for (int l = 0; l < W<T>; ++l) { ship[l] = std::min(i0 + l, B - 1); k[l] = kk[ship[l]]; }
        V x[7][3];                               // a, eta, nu, eta1, eta2, u_prev, u_tdc
        for (int v = 0; v < 7; ++v)
            for (int l = 0; l < W<T>; ++l)
                for (int j = 0; j < 3; ++j) x[v][j][l] = in[v][ship[l] * 3 + j];
        V* a = x[0];
        V* eta = x[1];
        V* nu = x[2];
        V* utdc = x[6];
        bool wild[W<T>];
        for (int l = 0; l < W<T>; ++l) {
            wild[l] = !(std::isfinite(a[0][l]) && std::isfinite(a[1][l]) && std::isfinite(a[2][l]));
            if (wild[l]) for (int j = 0; j < 3; ++j) a[j][l] = T(0);
        }
        const V a_clean[3] = {a[0], a[1], a[2]};
        V ai[3] = {a[0], a[1], a[2]};
        if (c.env_frame == 1) {                  // body_to_inertial(psi, a)
            for (int l = 0; l < W<T>; ++l) {
                const T cs = std::cos(eta[2][l]), sn = std::sin(eta[2][l]);
                ai[0][l] = cs * a[0][l] - sn * a[1][l];
                ai[1][l] = sn * a[0][l] + cs * a[1][l];
            }
        }
        V U[3];
        for (int j = 0; j < 3; ++j)
            U[j] = c.env_mode == 1 ? c.scale_direct * ai[j] : utdc[j] + c.gain[j] * (c.scale * ai[j]);
        V up_n[3], e1_n[3], e2_n[3];
        for (int j = 0; j < 3; ++j) {            // D16 (TDCController.commit)
            up_n[j] = c.tde == 0 ? utdc[j] : U[j];
            e2_n[j] = x[3][j];
            e1_n[j] = eta[j];
        }
        // the actuator (LOOP step 2): tau_app held in the body frame; D16 'applied' takes U_app
        V S6[6], tau_d[3], tau_a[3], U_a[3], sat, arec[10];
        if (actuated) {
            for (int l = 0; l < W<T>; ++l)
                for (int i = 0; i < 6; ++i) S6[i][l] = act_in[ship[l] * 6 + i];
            actuate(c, S6, eta, nu, U, tau_d, tau_a, U_a, sat, arec);
            if (c.tde != 0)
                for (int j = 0; j < 3; ++j) up_n[j] = U_a[j];
        }
        V gt[3], G[3];                           // Disturbance._per_ship
        for (int l = 0; l < W<T>; ++l) {
            const int64_t kd = std::min(k[l], T_ - 1);
            const T* g = c.g_tilde + kd * c.gt_sk + ship[l] * c.gt_sb;
            for (int j = 0; j < 3; ++j) gt[j][l] = g[j];
            if (c.det_mask[kd] && c.det_scale > 0) {
                const T st = T(0.01) * std::sin((T)((double)kd * c.h_d));
                const T uu = nu[0][l], vv = nu[1][l], rr = nu[2][l];
                const T det[3] = {T(0.1) * (vv * vv * vv) + T(0.06) * uu + st, uu * rr + T(0.1) * uu + st,
                                  T(0.4) * uu * rr + vv * vv + st};             // eq. 53 (D7)
                for (int j = 0; j < 3; ++j) G[j][l] = gt[j][l] + c.det_scale * det[j];
            } else {
                for (int j = 0; j < 3; ++j) G[j][l] = gt[j][l];
            }
        }
        V en[3] = {eta[0], eta[1], eta[2]}, nn[3] = {nu[0], nu[1], nu[2]};
        rk4(c, en, nn, U, G, actuated ? tau_a : nullptr);
        uint8_t bad[W<T>];
        for (int l = 0; l < W<T>; ++l) {
            const bool crossed = divergence(c, en, nn, l) != 0;
            bad[l] = (crossed || wild[l]) ? 1 : 0;
            if (bad[l]) for (int j = 0; j < 3; ++j) { en[j][l] = eta[j][l]; nn[j][l] = nu[j][l]; }
        }
        V rd[3], rdd[3], rddd[3];                // the reference at k_i + 1 (ShipBatch.reference)
        for (int l = 0; l < W<T>; ++l) {
            const int64_t kr = std::min(k[l] + 1, T_);
            for (int j = 0; j < 3; ++j) {
                rd[j][l] = eta_d[kr * 3 + j]; rdd[j][l] = eta_d_dot[kr * 3 + j]; rddd[j][l] = eta_d_ddot[kr * 3 + j];
            }
        }
        V e[3], ed[3], ut[3];
        tdc_law(c, false, en, nn, e1_n, e2_n, up_n, rd, rdd, rddd, e, ed, ut);
        const V* res[10] = {en, nn, e1_n, e2_n, up_n, U, ut, e, ed, a_clean};
        for (int l = 0; l < W<T> && i0 + l < B; ++l) {
            const int64_t b = i0 + l;
            for (int v = 0; v < 10; ++v)
                for (int j = 0; j < 3; ++j) outp[v][b * 3 + j] = res[v][j][l];
            bad_o[b] = bad[l];
            if (actuated)
                for (int i = 0; i < 6; ++i) act_out[b * 6 + i] = S6[i][l];
        }
    }
    return 0;
}

// vtanh over an array (tests: its accuracy against std::tanh; bench: its cost per element)
template <typename T> void tanh_array(int64_t n, const T* x, T* y) {
    typedef vec<T> V;
    int64_t i = 0;
    for (; i + W<T> <= n; i += W<T>) {
        V v;
        std::memcpy(&v, x + i, sizeof v);
        v = vtanh(v);
        std::memcpy(y + i, &v, sizeof v);
    }
    if (i < n) {
        V v = splat<T>(0);
        for (int64_t j = i; j < n; ++j) v[j - i] = x[j];
        v = vtanh(v);
        for (int64_t j = i; j < n; ++j) y[j] = v[j - i];
    }
}

}  // namespace

extern "C" {

// The ABI version the build defined (acship/fused/abi.py ABI_VERSION), and the names of the three
// argument lists in order, comma-separated (which: 0 IParam, 1 DParam as name:values, 2 PParam),
// which the loader compares with abi.py name by name.
int fused_abi_version() { return ACSHIP_ABI_VERSION; }
#define ACSHIP_NAME2(e, name) #name ","
#define ACSHIP_NAME3(e, name, n) #name ":" #n ","
const char* fused_abi_names(int which) {
    switch (which) {
        case 0: return ACSHIP_IPARAMS(ACSHIP_NAME2);
        case 1: return ACSHIP_DPARAMS(ACSHIP_NAME3);
        case 2: return ACSHIP_PPARAMS(ACSHIP_NAME2);
        case 3: return ACSHIP_EPARAMS(ACSHIP_NAME2);
        default: return "";
    }
}

// ships per block, and values of carried state per block (the caller allocates n_blocks times
// this for P_BLOB, in the scalar type): double, then float
int fused_block_width() { return W<double>; }
int64_t fused_block_doubles(int64_t Na, int64_t Nc) { return block_size<double>(Na, Nc); }
int fused_block_width_f32() { return W<float>; }
int64_t fused_block_floats(int64_t Na, int64_t Nc) { return block_size<float>(Na, Nc); }

// Run control steps [k0, k1) of an episode for every ship, in double or in float (the arrays of
// PParam in that type).  Returns 0, or a negative code: -1 bad sizes, -2 out of memory.
int fused_run(const int64_t* ip, const double* dp, void* const* pp) { return run<double>(ip, dp, pp); }
int fused_run_f32(const int64_t* ip, const double* dp, void* const* pp) { return run<float>(ip, dp, pp); }

// One control step of the vector env's ships (env_step above), in double or in float.
int fused_env_step(const int64_t* ip, const double* dp, void* const* pp) { return env_step<double>(ip, dp, pp); }
int fused_env_step_f32(const int64_t* ip, const double* dp, void* const* pp) { return env_step<float>(ip, dp, pp); }

void fused_tanh(int64_t n, const double* x, double* y) { tanh_array(n, x, y); }
void fused_tanh_f32(int64_t n, const float* x, float* y) { tanh_array(n, x, y); }

// What this build runs (bench, build.py): its vector path ("avx512", "avx2" or "portable", see
// ACSHIP_ISA), whether its threads are OpenMP's (1) or std::thread's (0), and the thread count
// that threads = 0 gives.
const char* fused_isa() { return ACSHIP_AVX512 ? "avx512" : ACSHIP_AVX2 ? "avx2" : "portable"; }
int fused_openmp() {
#ifdef _OPENMP
    return 1;
#else
    return 0;
#endif
}
int64_t fused_default_threads() { return default_threads(); }

// The machine's multiply-add rate (bench: the physical estimate): 8 independent chains of
// W-lane a = a * m + b, `iters` times; returns a sum so that nothing is optimised away.
double fused_muladd_loop(int64_t iters) {
    vd acc[8];
    for (int i = 0; i < 8; ++i) acc[i] = splat(1.0 + 1e-3 * i);
    const vd m = splat(0.999999), b = splat(1e-7);
    for (int64_t it = 0; it < iters; ++it)
        for (int i = 0; i < 8; ++i) acc[i] = acc[i] * m + b;
    double s = 0.0;
    for (int i = 0; i < 8; ++i)
        for (int l = 0; l < W<double>; ++l) s += acc[i][l];
    return s;
}

// The same with fused multiply-adds where the target has them (-march=native): 64 independent
// a = fma(a, m, b) per iteration, a loop GCC turns into vector FMA instructions.
double fused_fma_loop(int64_t iters) {
    double acc[64];
    for (int i = 0; i < 64; ++i) acc[i] = 1.0 + 1e-3 * i;
    for (int64_t it = 0; it < iters; ++it)
        for (int i = 0; i < 64; ++i) acc[i] = __builtin_fma(acc[i], 0.999999, 1e-7);
    double s = 0.0;
    for (int i = 0; i < 64; ++i) s += acc[i];
    return s;
}

}  // extern "C"

// ------------------------------------------------------------------ golden vectors (tests)
// The kernel's pieces one at a time, in double, for n samples given as arrays (sample i in lane
// i mod W of its block; a block's spare lanes repeat the last sample and are not written), with
// the parameters of fused_run (ip, dp): tests/test_fused_golden.py compares each with the Python
// function it mirrors at random inputs.
namespace {
typedef vec<double> GV;
inline void g_load(const double* x, int64_t n, int64_t i0, int dim, GV* out) {
    for (int l = 0; l < W<double>; ++l) {
        const int64_t i = std::min(i0 + l, n - 1);
        for (int j = 0; j < dim; ++j) out[j][l] = x[i * dim + j];
    }
}
inline void g_store(double* x, int64_t n, int64_t i0, int dim, const GV* v) {
    for (int l = 0; l < W<double> && i0 + l < n; ++l)
        for (int j = 0; j < dim; ++j) x[(i0 + l) * dim + j] = v[j][l];
}
inline Ctx<double> g_ctx(const int64_t* ip, const double* dp) {
    Ctx<double> c{};
    unpack_params(c, ip, dp);
    return c;
}
}  // namespace

extern "C" {

// (eta_dot, nu_dot) of the plant (eq. 1, D1-D5): eta, nu, U, G, eta_dot, nu_dot (n, 3)
void fused_golden_derivative(const int64_t* ip, const double* dp, int64_t n, const double* eta, const double* nu,
                             const double* U, const double* G, double* eta_dot, double* nu_dot) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV e[3], v[3], u[3], g[3], ke[3], kn[3];
        g_load(eta, n, i0, 3, e); g_load(nu, n, i0, 3, v); g_load(U, n, i0, 3, u); g_load(G, n, i0, 3, g);
        derivative(c, e, v, u, g, ke, kn);
        g_store(eta_dot, n, i0, 3, ke); g_store(nu_dot, n, i0, 3, kn);
    }
}

// one control step of the plant, U and G held (D6): eta, nu in (n, 3) -> eta_out, nu_out
void fused_golden_rk4(const int64_t* ip, const double* dp, int64_t n, const double* eta, const double* nu,
                      const double* U, const double* G, double* eta_out, double* nu_out) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV e[3], v[3], u[3], g[3];
        g_load(eta, n, i0, 3, e); g_load(nu, n, i0, 3, v); g_load(U, n, i0, 3, u); g_load(G, n, i0, 3, g);
        rk4(c, e, v, u, g);
        g_store(eta_out, n, i0, 3, e); g_store(nu_out, n, i0, 3, v);
    }
}

// TDC at one step and its D16 commit with the applied U: ref = [eta_d, eta_d_dot, eta_d_ddot] (9);
// eta1, eta2, uprev (n, 3) are the histories in and the advanced histories out; e, e_dot, u_tdc out
void fused_golden_tdc(const int64_t* ip, const double* dp, int64_t n, int64_t first, const double* eta,
                      const double* nu, double* eta1, double* eta2, double* uprev, const double* ref, const double* U,
                      double* e, double* e_dot, double* u_tdc) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV x[3], v[3], x1[3], x2[3], up[3], u[3], er[3], ed[3], ut[3];
        g_load(eta, n, i0, 3, x); g_load(nu, n, i0, 3, v); g_load(eta1, n, i0, 3, x1);
        g_load(eta2, n, i0, 3, x2); g_load(uprev, n, i0, 3, up); g_load(U, n, i0, 3, u);
        tdc_law(c, first != 0, x, v, x1, x2, up, ref, ref + 3, ref + 6, er, ed, ut);
        tdc_commit(c, x, ut, u, up, x1, x2);
        g_store(e, n, i0, 3, er); g_store(e_dot, n, i0, 3, ed); g_store(u_tdc, n, i0, 3, ut);
        g_store(eta1, n, i0, 3, x1); g_store(eta2, n, i0, 3, x2); g_store(uprev, n, i0, 3, up);
    }
}

// the held Gamma_k at step k (eq. 53 when in_window): nu, gt (Gamma_tilde_k) in (n, 3) -> G
void fused_golden_gamma(const int64_t* ip, const double* dp, int64_t n, int64_t k, int64_t in_window,
                        const double* nu, const double* gt, double* G) {
    Ctx<double> c = g_ctx(ip, dp);
    uint8_t* mask = (uint8_t*)std::calloc((size_t)(k + 1), 1);
    if (!mask) return;
    mask[k] = in_window != 0;
    c.det_mask = mask;
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV v[3], g[3], out[3];
        g_load(nu, n, i0, 3, v); g_load(gt, n, i0, 3, g);
        held_gamma(c, k, v, g, out);
        g_store(G, n, i0, 3, out);
    }
    std::free(mask);
}

// the plant derivative and one RK4 control step with a body-frame input tb held over the step (an
// actuator's tau_app, LOOP step 2) and the frame's Gamma: eta, nu, tb, G (n, 3)
void fused_golden_derivative_body(const int64_t* ip, const double* dp, int64_t n, const double* eta,
                                  const double* nu, const double* tb, const double* G, double* eta_dot,
                                  double* nu_dot) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV e[3], v[3], t[3], g[3], ke[3], kn[3];
        g_load(eta, n, i0, 3, e); g_load(nu, n, i0, 3, v); g_load(tb, n, i0, 3, t); g_load(G, n, i0, 3, g);
        derivative(c, e, v, t, g, ke, kn, t);
        g_store(eta_dot, n, i0, 3, ke); g_store(nu_dot, n, i0, 3, kn);
    }
}
void fused_golden_rk4_body(const int64_t* ip, const double* dp, int64_t n, const double* eta, const double* nu,
                           const double* tb, const double* G, double* eta_out, double* nu_out) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV e[3], v[3], t[3], g[3];
        g_load(eta, n, i0, 3, e); g_load(nu, n, i0, 3, v); g_load(tb, n, i0, 3, t); g_load(G, n, i0, 3, g);
        rk4(c, e, v, t, g, t);
        g_store(eta_out, n, i0, 3, e); g_store(nu_out, n, i0, 3, v);
    }
}

// One actuator step (ip's actuator, limits or cybership2) from the inertial demand U at heading
// eta[2] and body velocity nu (n, 3): state (n, 6) in and out (limits r, x; cybership2 n, delta, 0),
// tau_demand, tau_applied, U_applied (n, 3), saturated (n,) 0 or 1, rec (n, 10) the recorded
// commands (the first n_act_rec).  Returns 0, or -1 for the ideal kind.
int fused_golden_actuator(const int64_t* ip, const double* dp, int64_t n, const double* U, const double* eta,
                          const double* nu, double* state, double* tau_d, double* tau_a, double* U_a, double* sat,
                          double* rec) {
    Ctx<double> c = g_ctx(ip, dp);
    if (c.act != ACT_LIMITS && c.act != ACT_CS2) return -1;
    c.o_act = 0;
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV S[6], e[3], v[3], u[3], td[3], ta[3], ua[3], s, r[10];
        g_load(state, n, i0, 6, S); g_load(eta, n, i0, 3, e); g_load(nu, n, i0, 3, v); g_load(U, n, i0, 3, u);
        for (int i = 0; i < 10; ++i) r[i] = splat(0.0);
        actuate(c, S, e, v, u, td, ta, ua, s, r);
        g_store(state, n, i0, 6, S); g_store(tau_d, n, i0, 3, td); g_store(tau_a, n, i0, 3, ta);
        g_store(U_a, n, i0, 3, ua); g_store(sat, n, i0, 1, &s); g_store(rec, n, i0, 10, r);
    }
    return 0;
}

// CyberShip II's allocation alone: the box (lo, hi) and the clipped pseudo-inverse f (n, 5) for a
// body demand tau (n, 3) at surge speed u (n,) and shaft speeds nstate (n, 3)
void fused_golden_allocation(const int64_t* ip, const double* dp, int64_t n, const double* tau, const double* u,
                             const double* nstate, double* f, double* lo, double* hi) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i = 0; i < n; ++i)
        cs2_allocate(c.ap, u[i], nstate + 3 * i, tau + 3 * i, f + 5 * i, lo + 5 * i, hi + 5 * i);
}

// the divergence test on the state after a plant step: eta, nu (n, 3) -> code (n,) 0, 1 or 2
void fused_golden_divergence(const int64_t* ip, const double* dp, int64_t n, const double* eta, const double* nu,
                             int64_t* code) {
    const Ctx<double> c = g_ctx(ip, dp);
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV e[3], v[3];
        g_load(eta, n, i0, 3, e); g_load(nu, n, i0, 3, v);
        for (int l = 0; l < W<double> && i0 + l < n; ++l) code[i0 + l] = divergence(c, e, v, l);
    }
}

// the D26 critic loop count and e_n: e0, a (n,) -> steps, en (n,)
void fused_golden_critic_steps(int64_t n, const double* e0, const double* a, double tol, int64_t cap, double* steps,
                               double* en) {
    for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
        GV x[1], y[1], out[1], e[1];
        g_load(e0, n, i0, 1, x); g_load(a, n, i0, 1, y);
        out[0] = closed_form_steps(x[0], y[0], tol, cap, e[0]);
        g_store(steps, n, i0, 1, out); g_store(en, n, i0, 1, e);
    }
}

// One AC step of the learner (critic loop, actor loop, u_AC; learning/fast.py FastHDPLearner.step)
// at control step k (k = 0: no stored c(t-h), no critic step) with learning rate rho: q (n, 12),
// alive (n,) uint8; W_a1 (n, 12, Na), W_c1 (n, 15, Nc) in; W_a2 (n, Na, 3), W_c2 (n, Nc) and
// c_prev (n, 15) in and out; u_ac (n, 3) out; stats (n, 5) out: J, e_c, e_a, n_critic, n_actor.
// Returns 0, or -2 out of memory.
int fused_golden_learner(const int64_t* ip, const double* dp, int64_t n, int64_t k, double rho, const double* q,
                         const uint8_t* alive_in, const double* Wa1, double* Wa2, const double* Wc1, double* Wc2,
                         double* cprev, double* u_ac, double* stats) {
    Ctx<double> c = g_ctx(ip, dp);
    layout(c);
    const int64_t Na = c.Na, Nc = c.Nc;
    double* rhos = (double*)std::malloc((size_t)(k + 1) * sizeof(double));
    const size_t bytes = ((size_t)c.n_vec * sizeof(GV) + 63) / 64 * 64;
    GV* S = (GV*)std::aligned_alloc(64, bytes);
    Scratch<double> sc;
    const bool ok = rhos && S && sc.alloc(Na, Nc);
    if (ok) {
        for (int64_t i = 0; i <= k; ++i) rhos[i] = rho;
        c.rho = rhos;
        for (int64_t i0 = 0; i0 < n; i0 += W<double>) {
            for (int64_t i = 0; i < c.n_vec; ++i) S[i] = splat(0.0);
            GV qq[12], alive = splat(0.0);
            g_load(q, n, i0, 12, qq);
            for (int l = 0; l < W<double>; ++l) {
                const int64_t b = std::min(i0 + l, n - 1);
                alive[l] = alive_in[b] ? 1.0 : 0.0;
                for (int64_t i = 0; i < 12 * Na; ++i) S[c.o_wa1 + i][l] = Wa1[b * 12 * Na + i];
                for (int64_t i = 0; i < Na * 3; ++i) S[c.o_wa2 + i][l] = Wa2[b * Na * 3 + i];
                for (int64_t i = 0; i < 15 * Nc; ++i) S[c.o_wc1 + i][l] = Wc1[b * 15 * Nc + i];
                for (int64_t i = 0; i < Nc; ++i) S[c.o_wc2 + i][l] = Wc2[b * Nc + i];
                for (int i = 0; i < 15; ++i) S[c.o_cprev + i][l] = cprev[b * 15 + i];
            }
            GV u[3], J, ec, ea, nc, na;
            learner_step(c, S, sc, k, qq, qq + 6, alive, u, J, ec, ea, nc, na);
            g_store(u_ac, n, i0, 3, u);
            const GV st[5] = {J, ec, ea, nc, na};
            for (int l = 0; l < W<double> && i0 + l < n; ++l) {
                const int64_t b = i0 + l;
                for (int j = 0; j < 5; ++j) stats[b * 5 + j] = st[j][l];
                for (int64_t i = 0; i < Na * 3; ++i) Wa2[b * Na * 3 + i] = S[c.o_wa2 + i][l];
                for (int64_t i = 0; i < Nc; ++i) Wc2[b * Nc + i] = S[c.o_wc2 + i][l];
                for (int i = 0; i < 15; ++i) cprev[b * 15 + i] = S[c.o_cprev + i][l];
            }
        }
    }
    std::free(S);
    std::free(rhos);
    return ok ? 0 : -2;
}

}  // extern "C"
