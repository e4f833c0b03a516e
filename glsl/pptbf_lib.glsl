/* SPDX-License-Identifier: GPL-3.0-or-later
 *
 * pptbf_lib.glsl -- Point Process Texture Basis Functions (Guehl, Allegre, Dischler, Benes, Galin,
 * "Semi-Procedural Textures Using Point Process Texture Basis Functions", CGF 39(4), EGSR 2020),
 * as a GLSL library: the function computed by the authors' GPU kernel, written from the project's
 * model specification (docs: shared pptbf-model.md; section numbers "§" below refer to it).
 *
 * Pure functions only: no #version, no layout/uniform/buffer/image declarations, no globals with
 * state. The entry point must define, BEFORE including this file:
 *
 *     int   pptbf_perm(int i);    // permutation table P[i], 0 <= i < 1024 (int)
 *     float pptbf_noise(int i);   // noise table T[i],       0 <= i < 1024 (float32)
 *
 * and may define PPTBF_PRECISE and PPTBF_EXACT (both default to the GLSL keyword `precise`;
 * define them empty where the dialect has no `precise`, e.g. Blender's Metal translation) and the
 * PPTBF_SPEC_* specialisation macros below. The parameters arrive as kernel values in the
 * PptbfParams struct (pptbf_params_unpack, glsl/README.md: the 128-byte packing).
 *
 * Entry: void pptbf_eval(vec2 uv, PptbfParams P, out float value, out float random)
 *   uv: the normalised pixel coordinate (u, v) = (i/W, j/H) BEFORE the shift (§1.4).
 *   With PPTBF_CELLS 1 two more outputs: out vec4 cell0, out vec2 cell1 (pptbf_cells).
 *
 * GLSL subset: GLSL 4.30 core features only (4.50 for Vulkan); no recursion, no double, no
 * globals, fixed-size arrays (the point set: 36 points with cell centre and half-size), arrays
 * passed to functions only inside structs, explicit integer/unsigned conversions.
 *
 * Reference-platform quirks reproduced explicitly (spec §9, §13):
 *  - float -> uint of seeds: pptbf_U (0xFFFFFFFF for a <= -1, NaN, a >= 2^32; 0 for -1 < a < 0);
 *  - int % of negative values: unsigned remainder of the bit patterns (pptbf_rem, pptbf_phi,
 *    pptbf_rem_row);
 *  - acos: Mesa's polynomial (pptbf_acos), bitwise equal to llvmpipe's acos;
 *  - mix(p, q, w) = p + w*(q - p) (pptbf_mix);
 *  - compiler rewrites of the reference: sub-division cut fractions k = fl(0.2*0.9), omega = 0.5 - Y
 *    (0.6 - X) (§4.3) and the offset form of lambda_p (§5.4.3), written out;
 *  - unfused a*b + c, no value-changing algebra: the seed arguments are PPTBF_PRECISE, and the
 *    geometry (domain transform, pavements, point set, relaxation, jitter, the cellular window's
 *    walk, bisection, polygon, chamfer and Bezier) is PPTBF_EXACT, i.e. evaluated as written
 *    (an optimiser that folds (p + b) - p to b, as GLSL allows without `precise`, moves cell
 *    borders by an ulp; the reference evaluates these literally, spec §9.7). The window and
 *    feature arithmetic is left to the compiler (ulp-level only; it is where the reference's own
 *    compile differs from the source most, and GPUs may contract it freely).
 */

#ifndef PPTBF_PRECISE
#define PPTBF_PRECISE precise
#endif
#ifndef PPTBF_EXACT
#define PPTBF_EXACT precise
#endif

/* Optional compile-time specialisation (glsl_params.spec_defines() derives them from the
 * parameters). The default is the generic code. A specialised build evaluates only parameter
 * sets of its class (others give NaN): code that cannot run is not compiled, which matters on
 * CPU rasterisers (llvmpipe pays for the stack and registers of code it never executes).
 *   PPTBF_SPEC_TILING   -1 any; 0 pave (codes 0-9); 1 paved (10-13); 2 paveb (14, 15); 3 pavec
 *   PPTBF_SPEC_RELAX    1: relaxation code (codes 2, 3) present; 0: absent
 *   PPTBF_SPEC_CELLULAR 1: cellular window present; 0: absent (window blend 0, or bombing 3, 4)
 *   PPTBF_SPEC_SUBDIV   1: sub-division code present; 0: absent (psi = 0: codes without sub-division)
 *   PPTBF_SPEC_BOMB     -1 any; 0 no feature kernels (bombing 0, 5, other); 1 sums (1, 2);
 *                       3 priority; 4 maximum */
#ifndef PPTBF_SPEC_TILING
#define PPTBF_SPEC_TILING -1
#endif
/* PPTBF_PERIODIC 1: the periodic (seamless) mode of addon/core/periodic.py -- every hash input is
 * taken from the canonical copy of its cell (pavement cells, point seeds, value-noise lattice),
 * the geometry stays unwrapped. The period arrives in P.per / P.nz (pptbf_period_unpack). 0 (the
 * default): none of that code is compiled, the library is the reference function. */
#ifndef PPTBF_PERIODIC
#define PPTBF_PERIODIC 0
#endif
#if PPTBF_PERIODIC
#define PPTBF_PER_PARAM , ivec4 per  /* extra parameter of the pavements: the lattice period */
#define PPTBF_PER_ARG , T.per
#define PPTBF_HASHED(S, k, p) (S).sp[k] /* the position a point's seeds hash (canonical copy) */
#else
#define PPTBF_PER_PARAM
#define PPTBF_PER_ARG
#define PPTBF_HASHED(S, k, p) p
#endif
/* PPTBF_CELLS 1: pptbf_eval also returns the per-cell outputs of the nearest cell (docs/cells.md;
 * pptbf_cells below). 0 (the default): the library is token for token the one without them, so
 * the plain builds are bitwise and speed-wise unchanged. */
#ifndef PPTBF_CELLS
#define PPTBF_CELLS 0
#endif
#if PPTBF_CELLS
#define PPTBF_CELL_PARAMS , out vec4 cell0, out vec2 cell1
#else
#define PPTBF_CELL_PARAMS
#endif
#ifndef PPTBF_SPEC_RELAX
#define PPTBF_SPEC_RELAX 1
#endif
#ifndef PPTBF_SPEC_CELLULAR
#define PPTBF_SPEC_CELLULAR 1
#endif
#ifndef PPTBF_SPEC_SUBDIV
#define PPTBF_SPEC_SUBDIV 1
#endif
#ifndef PPTBF_SPEC_BOMB
#define PPTBF_SPEC_BOMB -1
#endif
#if PPTBF_SPEC_BOMB < 0
#define PPTBF_HAS_SUM true
#define PPTBF_HAS_PRIO true
#define PPTBF_HAS_MAX true
#else
#define PPTBF_HAS_SUM (PPTBF_SPEC_BOMB == 1)
#define PPTBF_HAS_PRIO (PPTBF_SPEC_BOMB == 3)
#define PPTBF_HAS_MAX (PPTBF_SPEC_BOMB == 4)
#endif

#define PPTBF_PI 3.1415927410125732      /* fl(pi) */
#define PPTBF_TWO_PI 6.2831854820251465  /* 2 fl(pi) */
#define PPTBF_HALF_PI 1.5707963705062866 /* fl(pi/2) */
#define PPTBF_MAXPTS 36
#define PPTBF_MAXNB 18

/* Kernel values (§1.2); integers already truncated on the host. */
struct PptbfParams {
  int tt;        /* tiling type 0..17 */
  float jitter;
  float zoom;    /* W / R ("paper") or 400 / R ("uv") */
  float alpha;   /* rotation, radians */
  float sx;      /* aspect ratio (x rescale) */
  float turbA;
  float turbG;
  float turbF;
  int winshape;
  float arity;
  float larp;
  float pw;      /* window norm */
  float lc;      /* window smoothness */
  float omega;   /* window blend */
  float sigw;    /* sigma of the cellular window */
  int bomb;
  float pf;      /* feature norm */
  float wc;      /* feature/window correlation */
  float eta;     /* anisotropy */
  int jmin;
  int jmax;
  float sigf;
  float sigv;
  int freq;
  float phase;   /* radians */
  float tau;
  float kappa;
  float theta;   /* radians */
  vec2 shift;
#if PPTBF_PERIODIC
  ivec4 per;     /* domain lattice period px, py and canonical origin ox, oy */
  ivec3 nz[4];   /* per turbulence octave: value-noise lattice period L (0: not wrapped), ox, oy */
#endif
};

/* The packed layout (8 vec4 = 128 bytes; the same in a UBO (std140), a push-constant block or
 * plain uniforms). Integers are stored as exact float values. See glsl/README.md. */
PptbfParams pptbf_params_unpack(vec4 s0, vec4 s1, vec4 s2, vec4 s3, vec4 s4, vec4 s5, vec4 s6,
                                vec4 s7)
{
  PptbfParams P;
  P.tt = int(s0.x);
  P.jitter = s0.y;
  P.zoom = s0.z;
  P.alpha = s0.w;
  P.sx = s1.x;
  P.turbA = s1.y;
  P.turbG = s1.z;
  P.turbF = s1.w;
  P.winshape = int(s2.x);
  P.arity = s2.y;
  P.larp = s2.z;
  P.pw = s2.w;
  P.lc = s3.x;
  P.omega = s3.y;
  P.sigw = s3.z;
  P.bomb = int(s3.w);
  P.pf = s4.x;
  P.wc = s4.y;
  P.eta = s4.z;
  P.jmin = int(s4.w);
  P.jmax = int(s5.x);
  P.sigf = s5.y;
  P.sigv = s5.z;
  P.freq = int(s5.w);
  P.phase = s6.x;
  P.tau = s6.y;
  P.kappa = s6.z;
  P.theta = s6.w;
  P.shift = s7.xy;
  return P;
}

#if PPTBF_PERIODIC
/* The period slots 8 - 12 after the 128-byte block (glsl_params.pack(..., period)):
 * s8 = (px, py, ox, oy), s9 + m = (L, ox, oy, 0) of turbulence octave m. */
void pptbf_period_unpack(inout PptbfParams P, vec4 s8, vec4 s9, vec4 s10, vec4 s11, vec4 s12)
{
  P.per = ivec4(s8);
  P.nz[0] = ivec3(s9.xyz);
  P.nz[1] = ivec3(s10.xyz);
  P.nz[2] = ivec3(s11.xyz);
  P.nz[3] = ivec3(s12.xyz);
}

/* o + ((n - o) mod p), p >= 1 (periodic.wrap): % only on non-negative operands (GLSL leaves
 * the sign of % undefined for negative ones). */
int pptbf_wrap(int n, int p, int o)
{
  int d = n - o;
  int r = (d >= 0) ? d % p : (p - 1) - ((-d - 1) % p);
  return o + r;
}
#endif

/* ---------------------------------------------------------------- conversions, PRNG (§0.2, §2) */

/* U(a): float -> u32 as on the reference (§0.2, §9.1). Never uint(negative). */
uint pptbf_U(float a)
{
  if (a <= -1.0 || !(a < 4294967296.0)) {
    return 0xFFFFFFFFu;
  }
  if (a < 0.0) {
    return 0u;
  }
  return uint(a);
}

/* rem(a, b), b > 0: unsigned remainder of the bit patterns (§0.2, §9.2). */
int pptbf_rem(int a, int b)
{
  return int(uint(a) % uint(b));
}

/* phi(n) = P[n mod 1024] for every int32 n (§2.2: n + 10240 for n < 0, then the unsigned
 * remainder; both steps preserve n mod 1024). */
int pptbf_phi(int n)
{
  return pptbf_perm(n & 1023);
}

/* seeding(a, b, 0) (§2.3); phic = phi(0), hoisted by the caller. */
uint pptbf_seed(uint a, uint b, int phic)
{
  int ia = int(a);
  int ib = int(b);
  int A = pptbf_phi(ia + pptbf_phi(ib + phic));
  int B = pptbf_phi(3 * ia + pptbf_phi(4 * ib + phic));
  return uint(A + 32768 * B);
}

/* The per-point seeds: point set (§4.3, from an int, no float -> uint issue), window (§5.1)
 * and feature (§6.1) streams. */
uint pptbf_pointset_seed(vec2 c, int phic)
{
  int sx = int(floor(15.0 * c.x)) + 10;
  int sy = int(floor(10.0 * c.y)) + 3;
  return pptbf_seed(uint(sx), uint(sy), phic);
}

uint pptbf_window_seed(vec2 p, int phic)
{
  PPTBF_PRECISE float ax = p.x * 12.0 + 7.0;
  PPTBF_PRECISE float ay = p.y * 12.0 + 1.0;
  return pptbf_seed(pptbf_U(ax), pptbf_U(ay), phic);
}

uint pptbf_feature_seed(vec2 p, int phic)
{
  PPTBF_PRECISE float ax = p.x * 15.0 + 2.0;
  PPTBF_PRECISE float ay = p.y * 15.0 + 5.0;
  return pptbf_seed(pptbf_U(ax), pptbf_U(ay), phic);
}

/* next() (§2.4): r = fl(fl(fl(s) / 2^32) * 2 - 1), in [-1, 1]. */
float pptbf_next(inout uint s)
{
  s = s * 3039177861u;
  float r = (float(s) * 2.3283064365386963e-10) * 2.0 - 1.0;
  return r;
}

/* ---------------------------------------------------------------- value noise (§2.5) */

float pptbf_mix(float p, float q, float w)
{
  PPTBF_EXACT float r = p + w * (q - p);
  return r;
}

float pptbf_inoise(int i, int j, int phik)
{
  return pptbf_noise((pptbf_phi(i) + 3 * pptbf_phi(j) + 5 * phik) % 1024);
}

float pptbf_cnoise2(float x, float y, int phi0)
{
  int i = int(floor(x));
  PPTBF_EXACT float fx = x - float(i);
  int j = int(floor(y));
  PPTBF_EXACT float fy = y - float(j);
  PPTBF_EXACT float tx = (fx * fx) * (3.0 - 2.0 * fx);
  PPTBF_EXACT float ty = (fy * fy) * (3.0 - 2.0 * fy);
  PPTBF_EXACT float a0 = pptbf_mix(pptbf_inoise(i, j, phi0), pptbf_inoise(i, j + 1, phi0), ty);
  PPTBF_EXACT float a1 = pptbf_mix(pptbf_inoise(i + 1, j, phi0), pptbf_inoise(i + 1, j + 1, phi0), ty);
  return pptbf_mix(a0, a1, tx);
}

#if PPTBF_PERIODIC
/* pptbf_cnoise2 with the lattice indices wrapped: w = (L, ox, oy), L = 0: not wrapped
 * (evaluator._cnoise2d's wrap). */
float pptbf_cnoise2w(float x, float y, int phi0, ivec3 w)
{
  int i = int(floor(x));
  PPTBF_EXACT float fx = x - float(i);
  int j = int(floor(y));
  PPTBF_EXACT float fy = y - float(j);
  PPTBF_EXACT float tx = (fx * fx) * (3.0 - 2.0 * fx);
  PPTBF_EXACT float ty = (fy * fy) * (3.0 - 2.0 * fy);
  int i1 = i + 1;
  int j1 = j + 1;
  if (w.x != 0) {
    i1 = pptbf_wrap(i1, w.x, w.y);
    i = pptbf_wrap(i, w.x, w.y);
    j1 = pptbf_wrap(j1, w.x, w.z);
    j = pptbf_wrap(j, w.x, w.z);
  }
  PPTBF_EXACT float a0 = pptbf_mix(pptbf_inoise(i, j, phi0), pptbf_inoise(i, j1, phi0), ty);
  PPTBF_EXACT float a1 = pptbf_mix(pptbf_inoise(i1, j, phi0), pptbf_inoise(i1, j1, phi0), ty);
  return pptbf_mix(a0, a1, tx);
}
#endif

/* ---------------------------------------------------------------- domain transform (§3) */

vec2 pptbf_transform(vec2 uv, PptbfParams P, int phi0)
{
  PPTBF_EXACT float x0 = uv.x + P.shift.x;
  PPTBF_EXACT float y0 = uv.y + P.shift.y;
  PPTBF_EXACT float a0 = P.turbA;
  PPTBF_EXACT float a1 = a0 * P.turbG;
  PPTBF_EXACT float a2 = a1 * P.turbG;
  PPTBF_EXACT float a3 = a2 * P.turbG;
  PPTBF_EXACT float fx = (P.turbF * x0) * P.zoom;
  PPTBF_EXACT float fy = (P.turbF * y0) * P.zoom;
  PPTBF_EXACT float X0 = fx * 0.5;
  PPTBF_EXACT float Y0 = fy * 0.5;
  PPTBF_EXACT float X2 = fx * 2.0;
  PPTBF_EXACT float Y2 = fy * 2.0;
  PPTBF_EXACT float X3 = fx * 4.0;
  PPTBF_EXACT float Y3 = fy * 4.0;
  PPTBF_EXACT float X = x0;
  PPTBF_EXACT float Y = y0;
  if (a0 != 0.0) { /* A = 0: every term is 0 * noise = +-0 (x0 >= 10 is unchanged) */
#if PPTBF_PERIODIC
    /* the octave's lattice origin + 2 for the x displacement, + 5 in y for the y one */
    ivec3 ex = ivec3(0, 2, 0);
    ivec3 ey = ivec3(0, 0, 5);
    X = x0 + a0 * pptbf_cnoise2w(X0 + 2.0, Y0, phi0, P.nz[0] + ex);
    X = X + a1 * pptbf_cnoise2w(fx + 2.0, fy, phi0, P.nz[1] + ex);
    X = X + a2 * pptbf_cnoise2w(X2 + 2.0, Y2, phi0, P.nz[2] + ex);
    X = X + a3 * pptbf_cnoise2w(X3 + 2.0, Y3, phi0, P.nz[3] + ex);
    Y = y0 + a0 * pptbf_cnoise2w(X0, Y0 + 5.0, phi0, P.nz[0] + ey);
    Y = Y + a1 * pptbf_cnoise2w(fx, fy + 5.0, phi0, P.nz[1] + ey);
    Y = Y + a2 * pptbf_cnoise2w(X2, Y2 + 5.0, phi0, P.nz[2] + ey);
    Y = Y + a3 * pptbf_cnoise2w(X3, Y3 + 5.0, phi0, P.nz[3] + ey);
#else
    X = x0 + a0 * pptbf_cnoise2(X0 + 2.0, Y0, phi0);
    X = X + a1 * pptbf_cnoise2(fx + 2.0, fy, phi0);
    X = X + a2 * pptbf_cnoise2(X2 + 2.0, Y2, phi0);
    X = X + a3 * pptbf_cnoise2(X3 + 2.0, Y3, phi0);
    Y = y0 + a0 * pptbf_cnoise2(X0, Y0 + 5.0, phi0);
    Y = Y + a1 * pptbf_cnoise2(fx, fy + 5.0, phi0);
    Y = Y + a2 * pptbf_cnoise2(X2, Y2 + 5.0, phi0);
    Y = Y + a3 * pptbf_cnoise2(X3, Y3 + 5.0, phi0);
#endif
  }
  PPTBF_EXACT float ca = cos(-P.alpha);
  PPTBF_EXACT float sa = sin(-P.alpha);
  PPTBF_EXACT float x = 100.0 + ((X * ca + Y * sa) / P.sx) * P.zoom;
  PPTBF_EXACT float y = 100.0 + ((-X) * sa + Y * ca) * P.zoom;
  return vec2(x, y);
}

/* ---------------------------------------------------------------- point process (§4) */

/* Tiling code -> base tiling (0 pave, 1 paved, 2 paveb, 3 pavec), psi, D, N, nrelax, (r_x, r_y). */
struct PptbfTiling {
  int base;
  float psi;
  int D;
  int N;
  int nrelax;
  float rx;
  float ry;
#if PPTBF_PERIODIC
  ivec4 per;   /* P.per: the pavements' lattice period and origin */
#endif
};

PptbfTiling pptbf_tiling(int tt)
{
  PptbfTiling T;
  T.base = 0;
  T.psi = 0.0;
  T.D = 1;
  T.N = 0;
  T.nrelax = 0;
  T.rx = 0.0;
  T.ry = 0.0;
  if (tt == 1) {
    T.psi = 0.5;
  }
  else if (tt == 2) {
    T.psi = 1.0;
    T.nrelax = 5;
  }
  else if (tt == 3) {
    T.psi = 0.5;
    T.nrelax = 5;
  }
  else if (tt == 4) {
    T.D = 2;
  }
  else if (tt == 5) {
    T.D = 3;
  }
  else if (tt == 6 || tt == 7) {
    T.psi = (tt == 7) ? 0.5 : 0.0;
    T.rx = 0.8;
    T.ry = 0.8;
  }
  else if (tt == 8 || tt == 9) {
    T.psi = (tt == 9) ? 0.5 : 0.0;
    T.rx = 0.8;
  }
  else if (tt >= 10 && tt <= 13) {
    T.base = 1;
    T.psi = (tt == 11 || tt == 13) ? 0.5 : 0.0;
    T.D = 0;
    T.N = (tt <= 11) ? 2 : 3;
  }
  else if (tt == 14 || tt == 15) {
    T.base = 2;
    T.psi = (tt == 15) ? 0.5 : 0.0;
    T.D = 0;
    T.N = 1;
  }
  else if (tt == 16 || tt == 17) {
    T.base = 3;
    T.psi = (tt == 17) ? 0.5 : 0.0;
    T.D = 0;
    T.N = 1;
  }
  return T;
}

/* 9 cells (centre, half-size) of a pavement. */
struct PptbfPave {
  vec2 c[9];
  vec2 h[9];
#if PPTBF_PERIODIC
  vec2 t[9];   /* integer shift: the cell seen from x is the canonical cell c + t */
#endif
};

/* First draw after seeding(a, b, 0). */
float pptbf_nu(uint a, uint b, int phic)
{
  uint s = pptbf_seed(a, b, phic);
  return pptbf_next(s);
}

/* rem(a, D) for the row offset, D in {1, 2, 3} (the tiling table): constant divisors (a runtime
 * integer division is scalar code on CPU rasterisers). */
int pptbf_rem_row(int a, int D)
{
  uint u = uint(a);
  if (D == 1) {
    return 0;
  }
  if (D == 2) {
    return int(u % 2u);
  }
  if (D == 3) {
    return int(u % 3u);
  }
  return int(u % uint(D));
}

/* pave (REGULAR / IRREGULAR / IRREGULARX), §4.2.1. Computed per row: the horizontal borders and
 * the row offset depend on the row only, and the right border of a cell is the left border of the
 * next one (same seed: (X_c + 1) + 5 = X_{c+1} + 5 exactly for these integer values), so each
 * distinct draw is made once. With r = 0 the draws are multiplied by 0 (the result is +-0 for any
 * draw), so they are not made. */
#if PPTBF_PERIODIC
/* pave of the periodic mode (tilings._pave_periodic): the seeds and the row offset use the
 * wrapped column / row indices (>= 0 with origins >= 0: no negative seed argument, §9.1), the
 * cell is built at the wrapped column / row, t = unwrapped - wrapped index. */
PptbfPave pptbf_pave_periodic(vec2 x, int D, float rx, float ry, int phic, ivec4 per)
{
  PptbfPave pv;
  int a = int(floor(x.x));
  int b = int(floor(x.y));
  for (int j = -1; j <= 1; j++) {
    int Yw = pptbf_wrap(b + j, per.y, per.w);
    PPTBF_EXACT float Yr = float(Yw);
    PPTBF_EXACT float Yt = float(pptbf_wrap(b + j + 1, per.y, per.w));
    PPTBF_EXACT float o = float(pptbf_wrap(Yw, D, 0)) / float(D);
    PPTBF_EXACT float eB = 0.0;
    PPTBF_EXACT float eT = 0.0;
    if (ry != 0.0) {
      eB = (pptbf_nu(3u, pptbf_U(Yr + 10.0), phic) * ry) * 0.5;
      eT = (pptbf_nu(3u, pptbf_U(Yt + 10.0), phic) * ry) * 0.5;
    }
    PPTBF_EXACT float hy = 0.5 * ((eT + 1.0) - eB);
    PPTBF_EXACT float cy = (Yr + eB) + hy;
    uint sy = pptbf_U(Yr + 10.0);
    PPTBF_EXACT float eL = 0.0;
    if (rx != 0.0) {
      eL = (pptbf_nu(pptbf_U(float(pptbf_wrap(a - 1, per.x, per.z)) + 5.0), sy, phic) * rx) * 0.5;
    }
    for (int i = -1; i <= 1; i++) {
      int n = 3 * (j + 1) + (i + 1);
      int Xw = pptbf_wrap(a + i, per.x, per.z);
      PPTBF_EXACT float Xc = float(Xw);
      PPTBF_EXACT float eR = 0.0;
      if (rx != 0.0) { /* wrap(X + 1) is the next column's wrap(X'): eR is its eL */
        eR = (pptbf_nu(pptbf_U(float(pptbf_wrap(a + i + 1, per.x, per.z)) + 5.0), sy, phic) * rx) * 0.5;
      }
      PPTBF_EXACT float hx = 0.5 * ((eR + 1.0) - eL);
      PPTBF_EXACT float cx = ((Xc + o) + eL) + hx;
      pv.c[n] = vec2(cx, cy);
      pv.h[n] = vec2(hx, hy);
      pv.t[n] = vec2(float(a + i - Xw), float(b + j - Yw));
      eL = eR;
    }
  }
  return pv;
}

/* The canonical copy of a tabulated cell of the deterministic tilings (tilings._home_rows,
 * pavement_periodic): centre (a, b) + num / den + d with num exact (half-)integers; its home unit
 * square is (a, b) + floor(num / den), wrapped, and the centre is rebuilt there as
 * (wrapped home + fl((num - k den) / den)) + d. t = home - wrapped home. */
vec2 pptbf_home_cell(int a, int b, vec2 num, float den, vec2 d, ivec4 per, out vec2 t)
{
  vec2 k = floor(num / den);
  int hx = a + int(k.x);
  int hy = b + int(k.y);
  int wx = pptbf_wrap(hx, per.x, per.z);
  int wy = pptbf_wrap(hy, per.y, per.w);
  PPTBF_EXACT vec2 local = (num - k * den) / den;
  PPTBF_EXACT float cx = (float(wx) + local.x) + d.x;
  PPTBF_EXACT float cy = (float(wy) + local.y) + d.y;
  t = vec2(float(hx - wx), float(hy - wy));
  return vec2(cx, cy);
}
#define PPTBF_PAVED_C(n, nx, ny) pv.c[n] = pptbf_home_cell(a, b, vec2(nx, ny), fM, vec2(0.0), per, pv.t[n])
#define PPTBF_PAVEB_C(n, mx, my, d) pv.c[n] = pptbf_home_cell(a, b, vec2(float(mx), float(my)), 5.0, vec2(d), per, pv.t[n])
#else
#define PPTBF_PAVED_C(n, nx, ny) pv.c[n] = pptbf_paved_c(fa, fb, nx, ny, fM)
#define PPTBF_PAVEB_C(n, mx, my, d) pv.c[n] = pptbf_paveb_c(fa, fb, mx, my, d)
#endif

PptbfPave pptbf_pave(vec2 x, int D, float rx, float ry, int phic)
{
  PptbfPave pv;
  int a = int(floor(x.x));
  int b = int(floor(x.y));
  for (int j = -1; j <= 1; j++) {
    PPTBF_EXACT float Yr = float(b) + float(j);
    PPTBF_EXACT float o = float(pptbf_rem_row(int(Yr), D)) / float(D);
    PPTBF_EXACT float eB = 0.0;
    PPTBF_EXACT float eT = 0.0;
    if (ry != 0.0) {
      eB = (pptbf_nu(3u, pptbf_U(Yr + 10.0), phic) * ry) * 0.5;
      eT = (pptbf_nu(3u, pptbf_U((Yr + 1.0) + 10.0), phic) * ry) * 0.5;
    }
    PPTBF_EXACT float hy = 0.5 * ((eT + 1.0) - eB);
    PPTBF_EXACT float cy = (Yr + eB) + hy;
    uint sy = pptbf_U(Yr + 10.0);
    PPTBF_EXACT float eL = 0.0;
    if (rx != 0.0) {
      eL = (pptbf_nu(pptbf_U((float(a) + float(-1)) + 5.0), sy, phic) * rx) * 0.5;
    }
    for (int i = -1; i <= 1; i++) {
      int n = 3 * (j + 1) + (i + 1);
      PPTBF_EXACT float Xc = float(a) + float(i);
      PPTBF_EXACT float eR = 0.0;
      if (rx != 0.0) {
        eR = (pptbf_nu(pptbf_U((Xc + 1.0) + 5.0), sy, phic) * rx) * 0.5;
      }
      PPTBF_EXACT float hx = 0.5 * ((eR + 1.0) - eL);
      PPTBF_EXACT float cx = ((Xc + o) + eL) + hx;
      pv.c[n] = vec2(cx, cy);
      pv.h[n] = vec2(hx, hy);
      eL = eR;
    }
  }
  return pv;
}

/* One cell of paved: coordinate = a + num/M (numerators are small exact values). */
vec2 pptbf_paved_c(float fa, float fb, float nx, float ny, float fM)
{
  PPTBF_EXACT float cx = fa + nx / fM;
  PPTBF_EXACT float cy = fb + ny / fM;
  return vec2(cx, cy);
}

/* paved (CROSS), N in {2, 3}, §4.2.2. */
PptbfPave pptbf_paved(vec2 x, int N PPTBF_PER_PARAM)
{
  PptbfPave pv;
  int a = int(floor(x.x));
  int b = int(floor(x.y));
  PPTBF_EXACT float fa = float(a);
  PPTBF_EXACT float fb = float(b);
  PPTBF_EXACT float fx = x.x - fa;
  PPTBF_EXACT float fy = x.y - fb;
  int M = 2 * N;
  PPTBF_EXACT float fM = float(M);
  PPTBF_EXACT float fN = float(N);
  PPTBF_EXACT float N2 = fN * 0.5;
  PPTBF_EXACT float tqx = fx * fM;
  PPTBF_EXACT float tqy = fy * fM;
  int qx = int(tqx);
  int qy = int(tqy);
  PPTBF_EXACT float hA = N2 / fM;
  PPTBF_EXACT float hB = 0.5 / fM;
  bool c1 = (qy <= qx && qx <= qy + N - 1);
  bool c2 = (qy - M <= qx && qx <= qy + N - 1 - M);
  if (c1 || c2) {
    PPTBF_EXACT float ry = float(qy);
    PPTBF_EXACT float rx = c1 ? float(qy) : float(qy - M);
    for (int i = 0; i < 3; i++) {
      PPTBF_EXACT float t = float(i - 1);
      PPTBF_PAVED_C(3 * i, (rx + t) + N2, (ry + t) + 0.5);
      pv.h[3 * i] = vec2(hA, hB);
      PPTBF_PAVED_C(3 * i + 1, (rx + float(i - 2)) + 0.5, (ry + t) + N2);
      pv.h[3 * i + 1] = vec2(hB, hA);
      PPTBF_PAVED_C(3 * i + 2, ((rx + t) + fN) + 0.5, (ry + float(i)) - N2);
      pv.h[3 * i + 2] = vec2(hB, hA);
    }
  }
  else {
    PPTBF_EXACT float rx = float(qx);
    PPTBF_EXACT float ry = (qx + 1 <= qy && qy <= qx + N) ? float(qx + 1) : float(qx + 1 - M);
    for (int i = 0; i < 3; i++) {
      PPTBF_EXACT float t = float(i - 1);
      PPTBF_PAVED_C(3 * i, (rx + t) + 0.5, (ry + t) + N2);
      pv.h[3 * i] = vec2(hB, hA);
      PPTBF_PAVED_C(3 * i + 1, (rx + t) + N2, (ry + float(i - 2)) + 0.5);
      pv.h[3 * i + 1] = vec2(hA, hB);
      PPTBF_PAVED_C(3 * i + 2, (rx + t) - N2, ((ry + t) + float(N - 1)) + 0.5);
      pv.h[3 * i + 2] = vec2(hA, hB);
    }
  }
  return pv;
}

/* One square of paveb: centre ((a + m_x/5) + d, (b + m_y/5) + d). */
vec2 pptbf_paveb_c(float fa, float fb, int mx, int my, float d)
{
  PPTBF_EXACT float cx = (fa + float(mx) / 5.0) + d;
  PPTBF_EXACT float cy = (fb + float(my) / 5.0) + d;
  return vec2(cx, cy);
}

/* paveb (BISQUARE), §4.2.3. */
PptbfPave pptbf_paveb(vec2 x PPTBF_PER_PARAM)
{
  PptbfPave pv;
  int a = int(floor(x.x));
  int b = int(floor(x.y));
  PPTBF_EXACT float fa = float(a);
  PPTBF_EXACT float fb = float(b);
  PPTBF_EXACT float fx = (x.x - fa) * 5.0;
  PPTBF_EXACT float fy = (x.y - fb) * 5.0;
  int qx = int(fx);
  int qy = int(fy);
  const float BIG = 0.2;
  const float SMALL = 0.1;
  bool found = false;
  int bx = 0;
  int by = 0;
  for (int i = 0; i < 3; i++) {
    for (int j = 0; j < 3; j++) {
      int cx = -2 + 2 * i + j;
      int cy = 1 - i + 2 * j;
      if (!found && qx >= cx && qx <= cx + 1 && qy >= cy && qy <= cy + 1) {
        found = true;
        bx = cx;
        by = cy;
      }
    }
  }
  if (found) {
    /* big cells for (ii, jj) = (0,1), (1,0), (1,1), (1,2), (2,1) */
    PPTBF_PAVEB_C(0, bx - 3 + 1, by - 1 + 2, BIG);
    PPTBF_PAVEB_C(1, bx - 3 + 2, by - 1 - 1, BIG);
    PPTBF_PAVEB_C(2, bx, by, BIG);
    PPTBF_PAVEB_C(3, bx - 3 + 4, by - 1 + 4 - 1, BIG);
    PPTBF_PAVEB_C(4, bx - 3 + 5, by - 1 + 2 - 2, BIG);
    PPTBF_PAVEB_C(5, bx - 1, by, SMALL);
    PPTBF_PAVEB_C(6, bx, by + 2, SMALL);
    PPTBF_PAVEB_C(7, bx + 2, by + 1, SMALL);
    PPTBF_PAVEB_C(8, bx + 1, by - 1, SMALL);
    for (int n = 0; n < 9; n++) {
      pv.h[n] = (n < 5) ? vec2(BIG) : vec2(SMALL);
    }
  }
  else {
    /* (q_x, q_y) is a small square; the partition of §4.2.3 is complete */
    PPTBF_PAVEB_C(0, qx, qy, SMALL);
    PPTBF_PAVEB_C(1, qx - 2, qy + 1, SMALL);
    PPTBF_PAVEB_C(2, qx + 1, qy + 2, SMALL);
    PPTBF_PAVEB_C(3, qx - 1, qy - 2, SMALL);
    PPTBF_PAVEB_C(4, qx + 2, qy - 1, SMALL);
    PPTBF_PAVEB_C(5, qx - 2, qy - 1, BIG);
    PPTBF_PAVEB_C(6, qx - 1, qy + 1, BIG);
    PPTBF_PAVEB_C(7, qx + 1, qy, BIG);
    PPTBF_PAVEB_C(8, qx, qy - 2, BIG);
    for (int n = 0; n < 9; n++) {
      pv.h[n] = (n < 5) ? vec2(SMALL) : vec2(BIG);
    }
  }
  return pv;
}

/* pavec (APAVEMENT), §4.2.4. Table entry = (OX + 8) | (OY + 8) << 4 | (2 SX) << 8 | (2 SY) << 10
 * (quarter units: lower-left corner OX, OY; half-size SX, SY), rows qq = 0..8, columns n = 0..8. */
PptbfPave pptbf_pavec(vec2 x PPTBF_PER_PARAM)
{
  const int TAB[81] = int[81](
    2713, 1976, 2491, 1707, 1435, 2427, 1673, 2440, 1703,
    1976, 2487, 2504, 1737, 2491, 1707, 1435, 2713, 1703,
    2491, 1976, 1737, 2777, 1499, 2508, 1980, 1707, 2713,
    1707, 2713, 1976, 2491, 1980, 2717, 2444, 1435, 2508,
    1435, 2713, 1707, 2460, 2427, 1673, 1976, 1980, 1912,
    2427, 2713, 1435, 2444, 1916, 1643, 2649, 1912, 1673,
    1673, 2440, 2713, 1435, 2427, 1912, 1639, 1643, 1707,
    2440, 1703, 2713, 1673, 1912, 2423, 1431, 2487, 1639,
    1703, 2709, 1972, 2487, 1976, 2713, 2440, 1431, 2423);
  PptbfPave pv;
  int a = int(floor(x.x));
  int b = int(floor(x.y));
  PPTBF_EXACT float fa = float(a);
  PPTBF_EXACT float fb = float(b);
  PPTBF_EXACT float fx = (x.x - fa) * 4.0;
  PPTBF_EXACT float fy = (x.y - fb) * 4.0;
  int qx = int(fx);
  int qy = int(fy);
  int qq = 0;
  if (qx >= 1 && qx <= 2 && qy >= 1 && qy <= 2) {
    qq = 0;
  }
  else if (qx >= 0 && qx <= 2 && qy == 3) {
    qq = 1;
  }
  else if (qx == 3 && qy == 3) {
    qq = 2;
  }
  else if (qx == 3 && qy == 2) {
    qq = 3;
  }
  else if (qx == 3 && qy == 1) {
    qq = 4;
  }
  else if (qx == 3 && qy == 0) {
    qq = 5;
  }
  else if (qx >= 1 && qx <= 2 && qy == 0) {
    qq = 6;
  }
  else if (qx == 0 && qy >= 0 && qy <= 1) {
    qq = 7;
  }
  else if (qx == 0 && qy == 2) {
    qq = 8;
  }
  for (int n = 0; n < 9; n++) {
    int e = TAB[qq * 9 + n];
    PPTBF_EXACT float ox = float((e & 15) - 8) * 0.25;
    PPTBF_EXACT float oy = float(((e >> 4) & 15) - 8) * 0.25;
    PPTBF_EXACT float hx = float((e >> 8) & 3) * 0.125;
    PPTBF_EXACT float hy = float((e >> 10) & 3) * 0.125;
#if PPTBF_PERIODIC
    vec2 num = vec2(float((e & 15) - 8), float(((e >> 4) & 15) - 8));
    pv.c[n] = pptbf_home_cell(a, b, num, 4.0, vec2(hx, hy), per, pv.t[n]);
#else
    PPTBF_EXACT float cx = (fa + ox) + hx;
    PPTBF_EXACT float cy = (fb + oy) + hy;
    pv.c[n] = vec2(cx, cy);
#endif
    pv.h[n] = vec2(hx, hy);
  }
  return pv;
}

PptbfPave pptbf_pavement(vec2 x, PptbfTiling T, int phic)
{
#if PPTBF_PERIODIC
#define PPTBF_PAVE_CALL pptbf_pave_periodic(x, T.D, T.rx, T.ry, phic, T.per)
#else
#define PPTBF_PAVE_CALL pptbf_pave(x, T.D, T.rx, T.ry, phic)
#endif
#if PPTBF_SPEC_TILING == 0
  return PPTBF_PAVE_CALL;
#elif PPTBF_SPEC_TILING == 1
  return pptbf_paved(x, T.N PPTBF_PER_ARG);
#elif PPTBF_SPEC_TILING == 2
  return pptbf_paveb(x PPTBF_PER_ARG);
#elif PPTBF_SPEC_TILING == 3
  return pptbf_pavec(x PPTBF_PER_ARG);
#else
  if (T.base == 1) {
    return pptbf_paved(x, T.N PPTBF_PER_ARG);
  }
  if (T.base == 2) {
    return pptbf_paveb(x PPTBF_PER_ARG);
  }
  if (T.base == 3) {
    return pptbf_pavec(x PPTBF_PER_ARG);
  }
  return PPTBF_PAVE_CALL;
#endif
}

/* The point set: positions p, (sub-)cell centres c and half-sizes h, generation order. */
struct PptbfPoints {
  vec2 p[PPTBF_MAXPTS];
  vec2 c[PPTBF_MAXPTS];
  vec2 h[PPTBF_MAXPTS];
#if PPTBF_PERIODIC
  vec2 sp[PPTBF_MAXPTS]; /* the canonical position the seeds hash; while the set is built: the
                            integer shift of the point's cell (PptbfPave.t) */
#endif
  int n;
};

/* PP_pointset for the 9 cells of a pavement (§4.3): each cell is cut into 1, 2 or 4 sub-cells,
 * each sub-cell emits the point centre + ((w draw) 0.9, (w' draw) 0.9) (x first). */
void pptbf_pointset(PptbfPave pv, float psi, int phic, inout PptbfPoints S)
{
#if !PPTBF_SPEC_SUBDIV
  /* psi = 0: zeta < psi never holds (zeta >= 0): one point per cell, at index n */
  for (int n = 0; n < 9; n++) {
    PPTBF_EXACT vec2 c = pv.c[n];
    PPTBF_EXACT vec2 h = pv.h[n];
    uint s = pptbf_pointset_seed(c, phic);
    pptbf_next(s); /* zeta */
    PPTBF_EXACT float rx = (h.x * pptbf_next(s)) * 0.9;
    PPTBF_EXACT float ry = (h.y * pptbf_next(s)) * 0.9;
    S.p[n] = vec2(c.x + rx, c.y + ry);
    S.c[n] = c;
    S.h[n] = h;
#if PPTBF_PERIODIC
    S.sp[n] = pv.t[n];
#endif
  }
  S.n = 9;
#else
  for (int n = 0; n < 9; n++) {
    PPTBF_EXACT vec2 c = pv.c[n];
    PPTBF_EXACT vec2 h = pv.h[n];
    uint s = pptbf_pointset_seed(c, phic);
    PPTBF_EXACT float zeta = 0.5 * pptbf_next(s) + 0.5;
    PPTBF_EXACT float dh = abs(h.x - h.y);
    PPTBF_EXACT float Lx = c.x - h.x;
    PPTBF_EXACT float By = c.y - h.y;
    /* cut fractions (chi, omega) per axis; chi = 1 means no cut along that axis */
    PPTBF_EXACT float chx = 1.0;
    PPTBF_EXACT float omx = 0.0;
    PPTBF_EXACT float chy = 1.0;
    PPTBF_EXACT float omy = 0.0;
    int nsx = 1;
    int nsy = 1;
    if (dh < 0.1 && zeta < psi) {
      /* quad split; k = fl(0.2 * 0.9), omega = 0.5 - Y (compiler rewrites of the reference) */
      PPTBF_EXACT float Yx = 0.17999999225139618 * pptbf_next(s);
      chx = 0.5 + Yx;
      omx = 0.5 - Yx;
      PPTBF_EXACT float Yy = 0.17999999225139618 * pptbf_next(s);
      chy = 0.5 + Yy;
      omy = 0.5 - Yy;
      nsx = 2;
      nsy = 2;
    }
    else if (h.x > h.y + 0.1 && zeta < psi) {
      PPTBF_EXACT float X = 0.2 * (0.5 * pptbf_next(s) + 0.5);
      chx = 0.4 + X;
      omx = 0.6 - X;
      nsx = 2;
    }
    else if (h.y > h.x + 0.1 && zeta < psi) {
      PPTBF_EXACT float X = 0.2 * (0.5 * pptbf_next(s) + 0.5);
      chy = 0.4 + X;
      omy = 0.6 - X;
      nsy = 2;
    }
    /* sub-cell centres and half-sizes (no cut: the cell itself) */
    PPTBF_EXACT vec2 c0 = c;
    PPTBF_EXACT vec2 c1 = c;
    PPTBF_EXACT vec2 w1 = h;
    PPTBF_EXACT vec2 w2 = h;
    if (nsx == 2 || nsy == 2) {
      w1 = vec2(((chx * 2.0) * h.x) * 0.5, ((chy * 2.0) * h.y) * 0.5);
      w2 = vec2(((omx * 2.0) * h.x) * 0.5, ((omy * 2.0) * h.y) * 0.5);
      c0 = vec2(Lx + w1.x, By + w1.y);
      c1 = vec2((Lx + (chx * 2.0) * h.x) + w2.x, (By + (chy * 2.0) * h.y) + w2.y);
    }
    /* emission order: bottom-left, bottom-right, top-left, top-right (sub-cell t of ns) */
    int ns = nsx * nsy;
    for (int t = 0; t < 4; t++) {
      if (t < ns) {
        bool right = (nsx == 2) && ((t & 1) == 1);
        bool top = (nsx == 2) ? (t >= 2) : (t == 1);
        PPTBF_EXACT vec2 sc = vec2(right ? c1.x : c0.x, top ? c1.y : c0.y);
        PPTBF_EXACT vec2 sh = vec2(right ? w2.x : w1.x, top ? w2.y : w1.y);
        PPTBF_EXACT float rx = (sh.x * pptbf_next(s)) * 0.9;
        PPTBF_EXACT float ry = (sh.y * pptbf_next(s)) * 0.9;
        int m = S.n;
        S.p[m] = vec2(sc.x + rx, sc.y + ry);
        S.c[m] = sc;
        S.h[m] = sh;
#if PPTBF_PERIODIC
        S.sp[m] = pv.t[n];
#endif
        S.n = m + 1;
      }
    }
  }
#endif
}

bool pptbf_inside(vec2 g, vec2 C, vec2 H)
{
  PPTBF_EXACT float x0 = C.x - H.x;
  PPTBF_EXACT float x1 = C.x + H.x;
  PPTBF_EXACT float y0 = C.y - H.y;
  PPTBF_EXACT float y1 = C.y + H.y;
  return x0 <= g.x && g.x <= x1 && y0 <= g.y && g.y <= y1;
}

/* The point set around q (§4.3 - §4.4). Without relaxation: PP_pointset of the 9 pavement cells
 * of q. With relaxation (codes 2, 3): for each pavement cell k of q, the point set of the pavement
 * around its centre, 'nrelax' synchronous relaxation steps, then the relaxed points inside cell k
 * are appended. (One call site each for the pavement and the point set: keeps the shader small.) */
#if PPTBF_SPEC_RELAX
/* Relaxation branch (codes 2, 3; §4.4): for each pavement cell of q, the point set of the pavement
 * around its centre, nrelax synchronous relaxation steps, then the relaxed points inside the cell
 * are appended (jitter-blended, §4.5). */
void pptbf_relaxed_points(vec2 q, PptbfTiling T, float jitter, int phic, inout PptbfPoints S)
{
  PptbfPave pq = pptbf_pavement(q, T, phic);
  for (int it = 1; it <= 9; it++) {
    PptbfPoints L;
    L.n = 0;
    pptbf_pointset(pptbf_pavement(pq.c[it - 1], T, phic), T.psi, phic, L);
#if PPTBF_PERIODIC
    for (int i = 0; i < L.n; i++) { /* canonical sub-cells -> the canonical frame of cell k */
      PPTBF_EXACT vec2 lp = L.p[i] + L.sp[i];
      PPTBF_EXACT vec2 lc = L.c[i] + L.sp[i];
      L.p[i] = lp;
      L.c[i] = lc;
    }
#endif
    PPTBF_EXACT vec2 C = pq.c[it - 1];
    PPTBF_EXACT vec2 H = pq.h[it - 1];
    PPTBF_EXACT float ctop = C.y + H.y;
    for (int rit = 0; rit < T.nrelax; rit++) {
      vec2 np[PPTBF_MAXPTS];
      for (int i = 0; i < L.n; i++) {
        PPTBF_EXACT vec2 g = L.p[i];
        np[i] = g;
        if (pptbf_inside(g, C, H)) {
          PPTBF_EXACT float d1 = 100000.0;
          PPTBF_EXACT float d2 = 100000.0;
          PPTBF_EXACT float d3 = 100000.0;
          int i1 = 0;
          int i2 = 0;
          int i3 = 0;
          for (int j = 0; j < L.n; j++) {
            if (j != i) {
              PPTBF_EXACT float ddx = L.p[j].x - g.x;
              PPTBF_EXACT float ddy = L.p[j].y - g.y;
              PPTBF_EXACT float d = sqrt(ddx * ddx + ddy * ddy);
              if (d < d1) {
                d3 = d2;
                i3 = i2;
                d2 = d1;
                i2 = i1;
                d1 = d;
                i1 = j;
              }
              else if (d < d2) {
                d3 = d2;
                i3 = i2;
                d2 = d;
                i2 = j;
              }
              else if (d < d3) {
                d3 = d;
                i3 = j;
              }
            }
          }
          PPTBF_EXACT vec2 dir = vec2(0.0);
          for (int t = 0; t < 3; t++) {
            int jt = (t == 0) ? i1 : ((t == 1) ? i2 : i3);
            PPTBF_EXACT vec2 dt = L.p[jt] - g;
            PPTBF_EXACT float nt = sqrt(dt.x * dt.x + dt.y * dt.y);
            if (nt == 0.0) {
              nt = 1.0;
            }
            dir = dir + (dt / nt) / nt;
          }
          PPTBF_EXACT float l = sqrt(dir.x * dir.x + dir.y * dir.y);
          if (l == 0.0) {
            l = 1.0;
          }
          PPTBF_EXACT vec2 ng = g - (dir / l) * 0.05;
          PPTBF_EXACT vec2 c = L.c[i];
          PPTBF_EXACT vec2 h = L.h[i];
          PPTBF_EXACT float xlo = (c.x - h.x) + 0.05;
          PPTBF_EXACT float xhi = (c.x + h.x) - 0.05;
          PPTBF_EXACT float ylo = (c.y - h.y) + 0.05;
          PPTBF_EXACT float yhi = (c.y + h.y) - 0.05;
          if (ng.x < xlo) {
            ng.x = xlo;
          }
          if (ng.x > xhi) {
            ng.x = xhi;
          }
          if (ng.y < ylo) {
            ng.y = ylo;
          }
          if (ng.y > ctop) { /* the base cell's top (§4.4, reproduced) */
            ng.y = yhi;
          }
          np[i] = ng;
        }
      }
      for (int i = 0; i < L.n; i++) {
        L.p[i] = np[i];
      }
    }
    for (int i = 0; i < L.n; i++) {
      if (pptbf_inside(L.p[i], C, H) && S.n < PPTBF_MAXPTS) {
        PPTBF_EXACT vec2 pj = L.p[i] * jitter + L.c[i] * (1.0 - jitter); /* §4.5 */
#if PPTBF_PERIODIC
        PPTBF_EXACT vec2 tk = pq.t[it - 1];
        PPTBF_EXACT vec2 pk = pj + tk;
        PPTBF_EXACT vec2 ck = L.c[i] + tk;
        S.sp[S.n] = pj;
        S.p[S.n] = pk;
        S.c[S.n] = ck;
#else
        S.p[S.n] = pj;
        S.c[S.n] = L.c[i];
#endif
        S.h[S.n] = L.h[i];
        S.n = S.n + 1;
      }
    }
  }
}
#endif

PptbfPoints pptbf_points(vec2 q, PptbfTiling T, float jitter, int phic)
{
  PptbfPoints S;
  S.n = 0;
#if PPTBF_SPEC_RELAX
  if (T.nrelax > 0) {
    pptbf_relaxed_points(q, T, jitter, phic, S);
    return S;
  }
#endif
  pptbf_pointset(pptbf_pavement(q, T, phic), T.psi, phic, S);
  for (int i = 0; i < S.n; i++) {
    PPTBF_EXACT vec2 pj = S.p[i] * jitter + S.c[i] * (1.0 - jitter); /* §4.5 */
#if PPTBF_PERIODIC
    /* blended in the canonical cell (the seeds hash it), then moved by the cell's shift */
    PPTBF_EXACT vec2 t = S.sp[i];
    PPTBF_EXACT vec2 pk = pj + t;
    PPTBF_EXACT vec2 ck = S.c[i] + t;
    S.sp[i] = pj;
    S.p[i] = pk;
    S.c[i] = ck;
#else
    S.p[i] = pj;
#endif
  }
  return S;
}

/* ---------------------------------------------------------------- distances, norms (§4.6, §5.3) */

/* max(a, b) as the kernel: a if a > b else b (NaN b is kept). */
float pptbf_max(float a, float b)
{
  return (a > b) ? a : b;
}

/* The pure Lp part of the norms: (|dx|^p + |dy|^p)^(1/p), invp = 1/p. */
float pptbf_lp(float dx, float dy, float p, float invp)
{
  return pow(pow(abs(dx), p) + pow(abs(dy), p), invp);
}

/* The rectangle-relative part of D_c (§4.6): max(e_x, e_y), e = |delta| / (distance from the point
 * to its cell border on the side of q). (One division per axis: the kernel's two branches give
 * -dx/den_l and dx/den_r, i.e. |dx| over the denominator of the side, up to the sign of a zero,
 * which no comparison sees.) */
float pptbf_erel(float dx, float dy, vec2 p, vec2 c, vec2 h)
{
  float denx = (dx < 0.0) ? (p.x - c.x) + h.x : (c.x + h.x) - p.x;
  float deny = (dy < 0.0) ? (p.y - c.y) + h.y : (c.y + h.y) - p.y;
  return pptbf_max(abs(dx) / denx, abs(dy) / deny);
}

/* Cell-aware distance D_c (§4.6) = (1 - larp) Lp + larp max(e_x, e_y); the Lp part n is given. */
float pptbf_cdist_n(float n, float dx, float dy, vec2 p, vec2 c, vec2 h, float larp)
{
  return (1.0 - larp) * n + larp * pptbf_erel(dx, dy, p, c, h);
}

/* Norm of §5.3 (window r_N and feature distance): Lp, blended with L-infinity for p > 2. */
float pptbf_norm(float dx, float dy, float p, float invp)
{
  float ax = abs(dx);
  float ay = abs(dy);
  float n = pptbf_lp(ax, ay, p, invp);
  if (p > 2.0) {
    n = (p - 2.0) * pptbf_max(ax, ay) + (1.0 - (p - 2.0)) * n;
  }
  return n;
}

/* ---------------------------------------------------------------- cellular window (§5.4) */

/* Mesa's acos (§5.4.1), bitwise equal to llvmpipe's. */
float pptbf_acos(float x)
{
  float ax = abs(x);
  float poly = PPTBF_HALF_PI +
               ax * (-0.21460181474685669 + ax * (0.08132463 + ax * (-0.02363318)));
  return PPTBF_HALF_PI - sign(x) * (PPTBF_HALF_PI - sqrt(1.0 - ax) * poly);
}

/* Geometry of the points for the norm-2 D_c of the cellular window (precomputed once per pixel)
 * and the evaluation mode of nearest(); every mode returns exactly the index of the full scan.
 *   0: the full scan of D_c (fallback: some denominator <= 0 or not finite);
 *   1: larp = 0: D = pow(|z - p|^2, 0.5) (the term 0 * e is 0 for finite e);
 *   2: larp = 1: D = max(e_x, e_y) (the term 0 * |z - p| is 0);
 *   3: 0 < larp < 1, all denominators > 0: the full D_c.
 * Modes 1-3 pre-select on a cheap approximation A >= 0 of D (mode 1: the squared distance;
 * modes 2, 3: reciprocals instead of divisions, sqrt instead of pow), which errs by < 1e-6
 * relative (pow(x, 0.5) is within 5e-7 of sqrt on llvmpipe, a few ulp on GPUs). Points with
 * A > A_min (1 + 1e-4) cannot be the minimum; if one candidate is left it is the result, if two
 * are left their exact D decide (lower index on a tie, as the scan), if more: the full scan. */
struct PptbfCellPts {
  vec2 p[PPTBF_MAXPTS];
  vec2 dl[PPTBF_MAXPTS]; /* (p - c) + h: denominators for delta < 0 */
  vec2 dr[PPTBF_MAXPTS]; /* (c + h) - p: denominators for delta >= 0 */
  vec2 il[PPTBF_MAXPTS]; /* 1 / dl */
  vec2 ir[PPTBF_MAXPTS]; /* 1 / dr */
  int n;
  int mode;
};

PptbfCellPts pptbf_cellpts(PptbfPoints S, float larp)
{
  PptbfCellPts G;
  G.n = S.n;
  bool positive = true;
  for (int k = 0; k < S.n; k++) {
    vec2 p = S.p[k];
    vec2 c = S.c[k];
    vec2 h = S.h[k];
    vec2 dl = (p - c) + h;
    vec2 dr = (c + h) - p;
    G.p[k] = p;
    G.dl[k] = dl;
    G.dr[k] = dr;
    G.il[k] = vec2(1.0) / dl;
    G.ir[k] = vec2(1.0) / dr;
    /* > 0 and finite (NaN fails the comparisons) */
    positive = positive && dl.x > 0.0 && dl.y > 0.0 && dr.x > 0.0 && dr.y > 0.0 &&
               dl.x < 1e30 && dl.y < 1e30 && dr.x < 1e30 && dr.y < 1e30;
  }
  if (larp == 1.0 && positive) {
    G.mode = 2;
  }
  else if (!positive) {
    G.mode = 0;
  }
  else {
    G.mode = (larp == 0.0) ? 1 : 3;
  }
  return G;
}

/* The exact D_c(z, p) with norm 2 (§4.6: pow(|d|, 2.0) is exact d*d, the root is pow(., 0.5)):
 * mode 0 / 3: the formula; 1: the Lp part alone; 2: the rectangle-relative part alone. */
float pptbf_cdist2(vec2 z, vec2 p, vec2 dl, vec2 dr, float larp, int mode)
{
  float dx = z.x - p.x;
  float dy = z.y - p.y;
  float n = pow(dx * dx + dy * dy, 0.5);
  float m = pptbf_max(abs(dx) / ((dx < 0.0) ? dl.x : dr.x), abs(dy) / ((dy < 0.0) ? dl.y : dr.y));
  return (mode == 1) ? n : ((mode == 2) ? m : (1.0 - larp) * n + larp * m);
}

float pptbf_len(vec2 v)
{
  PPTBF_EXACT float r = sqrt(v.x * v.x + v.y * v.y);
  return r;
}

/* ray(O, u; A, B) (interTriangle) with OA = O - A given. */
float pptbf_ray(vec2 OA, vec2 u, vec2 A, vec2 B)
{
  PPTBF_EXACT vec2 BA = B - A;
  PPTBF_EXACT vec2 e = BA / pptbf_len(BA);
  PPTBF_EXACT float r = (e.x * OA.y - e.y * OA.x) / (u.x * e.y - u.y * e.x);
  return r;
}

vec2 pptbf_bez(float t, vec2 P0, vec2 P1, vec2 P2)
{
  PPTBF_EXACT float mt = 1.0 - t;
  PPTBF_EXACT vec2 Q0 = t * P1 + mt * P0;
  PPTBF_EXACT vec2 Q1 = t * P2 + mt * P1;
  PPTBF_EXACT vec2 R = t * Q1 + mt * Q0;
  return R;
}

/* cv_0 for rE >= 0.0001 (§5.4.1 - §5.4.3); p = p_{s0}. The two or three boundary searches rho(theta)
 * (§5.4.2: walk, then bisection) run in one loop with a single nearest() scan per step, written
 * inline (no copies of the point arrays; one evaluation per step for all SIMD lanes, whatever
 * phase each lane is in). */
float pptbf_cellular(vec2 q, vec2 p, int s0, float rE, float rho0, PptbfPoints S, PptbfParams P)
{
  float larp = P.larp;
  PptbfCellPts G = pptbf_cellpts(S, larp);
  /* p again, as a value the compiler cannot identify with p: the reference evaluates p - z0 and
   * B_s - p literally, while an optimiser that sees p + b - p folds them to b (§9.7). */
  PPTBF_EXACT vec2 pl = G.p[s0];

  PPTBF_EXACT vec2 dq = q - p;
  PPTBF_EXACT vec2 u = dq / rE;
  PPTBF_EXACT float aq = pptbf_acos(clamp(u.x, -1.0, 1.0));
  if (u.y < 0.0) {
    aq = PPTBF_TWO_PI - aq;
  }
  float Delta = PPTBF_TWO_PI / pow(2.0, float(pptbf_U(P.arity + 0.5)));
  PPTBF_PRECISE float beta = Delta * rho0;
  PPTBF_PRECISE float ap = aq - beta;
  if (ap < 0.0) {
    ap = ap + PPTBF_TWO_PI;
  }
  PPTBF_EXACT float fj = float(int(ap / Delta));
  PPTBF_EXACT float Dj = Delta * fj;
  PPTBF_EXACT float D2 = 2.0 * Delta;
  PPTBF_EXACT float th0 = Dj + beta;
  PPTBF_EXACT float th1 = (Dj + Delta) + beta;

  /* l_c = 0: only lambda_p is used (ds enters as 0 * (1 - rE/ds): skipped, NaN cases only) */
  bool need_nb = !(P.lc == 0.0);
  int nsearch = need_nb ? 3 : 2;
  PPTBF_EXACT float c0 = 0.0;
  PPTBF_EXACT float s0v = 0.0;
  PPTBF_EXACT float r0 = 0.0;
  PPTBF_EXACT float c1 = 0.0;
  PPTBF_EXACT float s1v = 0.0;
  PPTBF_EXACT float r1 = 0.0;
  PPTBF_EXACT float c2 = 0.0;
  PPTBF_EXACT float s2v = 0.0;
  PPTBF_EXACT float r2 = 0.0;
  PPTBF_EXACT vec2 Sv = p;
  PPTBF_EXACT vec2 Ev = p;
  PPTBF_EXACT vec2 M = p;
  PPTBF_EXACT float o0x = 0.0;
  PPTBF_EXACT float o0y = 0.0;
  bool upper = false; /* alpha_q > alpha_M: the third search is theta2, else theta_-1 */
  for (int t = 0; t < nsearch; t++) {
    PPTBF_EXACT float th = th0;
    if (t == 1) {
      th = th1;
    }
    else if (t == 2) {
      th = upper ? (Dj + D2) + beta : (Dj - Delta) + beta;
    }
    PPTBF_EXACT float ct = cos(th);
    PPTBF_EXACT float st = sin(th);

    /* rho(theta) (celldist): walk from z0 = p + 0.1 (cos, sin) outwards with steps 0.2, 0.1, ...
     * (a step size is retried halved while 100 steps stay in the cell and it is >= 0.01), then
     * 5 bisection steps; rho = |p - z_m|. */
    PPTBF_EXACT vec2 z0 = vec2(p.x + 0.1 * ct, p.y + 0.1 * st);
    PPTBF_EXACT vec2 w = pl - z0; /* pl == p: see above */
    PPTBF_EXACT float dw = sqrt(w.x * w.x + w.y * w.y);
    PPTBF_EXACT float rho = 0.0;
    if (!(dw < 0.001)) {
      PPTBF_EXACT float dss = 0.2;
      PPTBF_EXACT vec2 v = -(w * (dss / dw));
      PPTBF_EXACT vec2 z = z0;
      PPTBF_EXACT vec2 zin = z0;
      PPTBF_EXACT vec2 zout = z0;
      PPTBF_EXACT vec2 zm = z0;
      int count = 0;
      int phase = 0; /* 0: walk, 1: bisection */
      int nbis = 0;

      /* Ray bound (larp = 0, mode 1; docs/osl.md "Culling"): test points zt = p + t u + s u_perp,
       * u the walk direction, a_k = p_k - p. D_k^2 - D_0^2 = |a|^2 - 2 (zt - p).a, so D_k >= D_0 + M
       * while t (u.a + M) <= (|a|^2 - 2 S |a| - 2 M S - M^2) / 2 = h_k, |s| <= S, with
       * M = 1e-5 (|a| + 8) + 4 ulp(C) above the float32 error of both distances (t <= 4). A test
       * with 0 <= t, t + 4 ulp(C) < min_k L_k (1 - 1e-4), |s| <= S / 2 is "inside" without a scan;
       * otherwise "outside" when the point kb of the smallest bound is nearer than s0 by 1e-5 on
       * the squared distances (then it wins the scan); else the scan below. The walk and
       * bisection advance in an inner loop through the tests so answered, so the 36-wide scan runs
       * only for the undecided tests (llvmpipe saves work only by fewer loop iterations). */
      vec2 uu = -w / dw;
      float ulpC = (max(abs(p.x), abs(p.y)) + 6.0) * 1.1920929e-7;
      float Sb = 16.0 * ulpC;
      float Lb = 4.0;
      int kb = -1;
      int nbd = (G.mode == 1) ? G.n : 0;
      for (int k = 0; k < nbd; k++) {
        vec2 a = G.p[k] - pl;
        float la = abs(a.x) + abs(a.y); /* >= |a| */
        float Mk = 1e-5 * (la + 8.0) + 4.0 * ulpC;
        float hk = 0.5 * ((((a.x * a.x + a.y * a.y) - 2.0 * Sb * la) - 2.0 * Mk * Sb) - Mk * Mk);
        float den = (uu.x * a.x + uu.y * a.y) + Mk;
        float Lk = 4.0;
        if (!(hk > 0.0)) {
          Lk = 0.0;
        }
        else if (den > 0.0 && hk < 4.0 * den) {
          Lk = hk / den;
        }
        if (k != s0 && Lk < Lb) {
          Lb = Lk;
          kb = k;
        }
      }
      if (G.mode != 1) {
        Lb = 0.0;
        kb = -1;
      }
      Lb = Lb * 0.9999;
      vec2 pkb = G.p[max(kb, 0)];
      int pend = -1; /* the scan's answer for the next test: 1 inside, 0 outside, -1 none */
      bool wdone = false;
      for (int guard = 0; guard < 1024; guard++) {
        PPTBF_EXACT vec2 zt;
        for (int c = 0; c < 1024; c++) {
          zt = (phase == 0) ? z + v : zm;
          vec2 wt = zt - pl;
          float tw = wt.x * uu.x + wt.y * uu.y;
          float sw = wt.y * uu.x - wt.x * uu.y;
          int res = pend;
          pend = -1;
          if (tw >= 0.0 && abs(sw) <= 0.5 * Sb && tw + 4.0 * ulpC < Lb) {
            res = 1;
          }
          else if (kb >= 0 && res < 0) {
            /* kb beats s0 in the scan (pow(x, 0.5) is within 5e-7 of sqrt, the squares within
             * 4 ulp: a margin of 1e-5 on the squares) */
            vec2 ek = zt - pkb;
            if (ek.x * ek.x + ek.y * ek.y < (wt.x * wt.x + wt.y * wt.y) * 0.99999) {
              res = 0;
            }
          }
          if (res < 0) {
            break;
          }
          bool inside = (res == 1);
          if (phase == 0) {
            z = zt;
            count++;
            if (!inside || count == 100) {
              dss = dss / 2.0;
              if (count == 100 && dss >= 0.01) {
                z = z0; /* retry with half the step */
                v = -(w * (dss / dw));
                count = 0;
              }
              else {
                phase = 1;
                zin = z - v;
                zout = z;
                zm = (zin + zout) / 2.0;
              }
            }
          }
          else {
            if (inside) {
              zin = zm;
            }
            else {
              zout = zm;
            }
            zm = (zin + zout) / 2.0;
            nbis++;
            if (nbis == 5) {
              wdone = true;
              break;
            }
          }
        }
        if (wdone) {
          break;
        }

        /* nz = nearest(zt) (cclosest) */
        int nz = 0;
        int nex = 0;
        int klo = 0;
        int khi = 0;
        bool full = (G.mode == 0);
        if (!full) {
          PPTBF_EXACT float a1 = 3.0e38;
          PPTBF_EXACT float a2 = 3.0e38;
          PPTBF_EXACT float a3 = 3.0e38;
          int i1 = 0;
          int i2 = 0;
          /* two loops of 18 (constant trip counts: unrolled, constant array indices) */
          for (int k = 0; k < 18; k++) {
            if (k < G.n) {
              PPTBF_EXACT vec2 d = zt - G.p[k];
              PPTBF_EXACT float a;
              if (G.mode == 1) {
                a = d.x * d.x + d.y * d.y;
              }
              else {
                PPTBF_EXACT vec2 il = G.il[k];
                PPTBF_EXACT vec2 ir = G.ir[k];
                PPTBF_EXACT float ex = abs(d.x) * ((d.x < 0.0) ? il.x : ir.x);
                PPTBF_EXACT float ey = abs(d.y) * ((d.y < 0.0) ? il.y : ir.y);
                a = max(ex, ey);
                if (G.mode == 3) {
                  a = (1.0 - larp) * sqrt(d.x * d.x + d.y * d.y) + larp * a;
                }
              }
              if (a < a1) {
                a3 = a2;
                a2 = a1;
                i2 = i1;
                a1 = a;
                i1 = k;
              }
              else if (a < a2) {
                a3 = a2;
                a2 = a;
                i2 = k;
              }
              else if (a < a3) {
                a3 = a;
              }
            }
          }
          for (int k = 18; k < PPTBF_MAXPTS; k++) {
            if (k < G.n) {
              PPTBF_EXACT vec2 d = zt - G.p[k];
              PPTBF_EXACT float a;
              if (G.mode == 1) {
                a = d.x * d.x + d.y * d.y;
              }
              else {
                PPTBF_EXACT vec2 il = G.il[k];
                PPTBF_EXACT vec2 ir = G.ir[k];
                PPTBF_EXACT float ex = abs(d.x) * ((d.x < 0.0) ? il.x : ir.x);
                PPTBF_EXACT float ey = abs(d.y) * ((d.y < 0.0) ? il.y : ir.y);
                a = max(ex, ey);
                if (G.mode == 3) {
                  a = (1.0 - larp) * sqrt(d.x * d.x + d.y * d.y) + larp * a;
                }
              }
              if (a < a1) {
                a3 = a2;
                a2 = a1;
                i2 = i1;
                a1 = a;
                i1 = k;
              }
              else if (a < a2) {
                a3 = a2;
                a2 = a;
                i2 = k;
              }
              else if (a < a3) {
                a3 = a;
              }
            }
          }
          PPTBF_EXACT float thr = a1 * 1.0001;
          if (a3 <= thr) {
            full = true; /* three or more candidates (rare) */
          }
          else if (a2 <= thr) {
            nex = 2; /* two candidates: their exact D, in index order */
            klo = min(i1, i2);
            khi = max(i1, i2);
          }
          else {
            nz = i1;
          }
        }
        if (full) {
          nex = G.n;
        }
        /* exact D_c of the candidates (two, or all points), scanned in index order: the first
         * strict minimum. One loop for both cases (llvmpipe runs a loop body at least once and
         * both sides of an if: one evaluation per step when no candidate needs it). In modes 1 - 3
         * the formula equals the mode's D exactly (0 * e = 0 and 0 * |z - p| = 0 for finite e). */
        PPTBF_EXACT float bd = 0.0;
        for (int e = 0; e < nex; e++) {
          int k = (nex == 2) ? ((e == 0) ? klo : khi) : e;
          PPTBF_EXACT float d = pptbf_cdist2(zt, G.p[k], G.dl[k], G.dr[k], larp, 0);
          if (e == 0 || d < bd) {
            bd = d;
            nz = k;
          }
        }

        pend = (nz == s0) ? 1 : 0; /* applied by the next pass of the inner loop (same zt) */
      }
      PPTBF_EXACT vec2 e = p - zm;
      rho = sqrt(e.x * e.x + e.y * e.y);
    }

    if (t == 0) {
      c0 = ct;
      s0v = st;
      r0 = rho;
    }
    else if (t == 1) {
      c1 = ct;
      s1v = st;
      r1 = rho;
      o0x = r0 * c0;
      o0y = r0 * s0v;
      Sv = vec2(p.x + o0x, p.y + o0y);
      Ev = vec2(p.x + r1 * c1, p.y + r1 * s1v);
      M = (Sv + Ev) / 2.0;
      if (need_nb) {
        PPTBF_EXACT vec2 mu = (M - p) / pptbf_len(M - p);
        PPTBF_EXACT float aM = pptbf_acos(clamp(mu.x, -1.0, 1.0));
        if (mu.y < 0.0) {
          aM = PPTBF_TWO_PI - aM;
        }
        PPTBF_EXACT float da = abs(aq - aM);
        if (da > D2 && aq < D2) {
          aM = aM - PPTBF_TWO_PI;
        }
        else if (da > D2 && aq > PPTBF_TWO_PI - D2) {
          aM = aM + PPTBF_TWO_PI;
        }
        upper = aq > aM;
      }
    }
    else {
      c2 = ct;
      s2v = st;
      r2 = rho;
    }
  }

  /* lambda_p: O - A = -(rho(theta0) cos theta0, rho(theta0) sin theta0) (§5.4.3) */
  PPTBF_EXACT float lp = pptbf_ray(vec2(-o0x, -o0y), u, Sv, Ev);
  PPTBF_EXACT float ds = 0.0;
  PPTBF_EXACT float db = 0.0;
  if (need_nb) {
    PPTBF_EXACT vec2 N = vec2(p.x + r2 * c2, p.y + r2 * s2v);
    PPTBF_EXACT vec2 Bs;
    PPTBF_EXACT vec2 C;
    if (upper) {
      PPTBF_EXACT vec2 Np = (N + Ev) / 2.0;
      PPTBF_EXACT float ls = pptbf_ray(-(M - p), u, M, Np);
      Bs = u * ls + p;
      PPTBF_EXACT float t = pptbf_len(Bs - M) / pptbf_len(Np - M);
      C = pptbf_bez(t, M, Ev, Np);
    }
    else {
      PPTBF_EXACT vec2 Np = (N + Sv) / 2.0;
      PPTBF_EXACT float ls = pptbf_ray(-(Np - p), u, Np, M);
      Bs = u * ls + p;
      PPTBF_EXACT float t = pptbf_len(Bs - Np) / pptbf_len(M - Np);
      C = pptbf_bez(t, Np, Sv, M);
    }
    ds = pptbf_len(Bs - pl);
    db = pptbf_len(C - p);
  }
  PPTBF_EXACT float cv;
  if (P.lc < 1.0) {
    if (need_nb) {
      cv = (1.0 - P.lc) * (1.0 - rE / lp) + P.lc * (1.0 - rE / ds);
    }
    else {
      cv = (1.0 - P.lc) * (1.0 - rE / lp);
    }
  }
  else if (P.lc < 2.0) {
    cv = (2.0 - P.lc) * (1.0 - rE / ds) + (P.lc - 1.0) * (1.0 - rE / db);
  }
  else {
    cv = 1.0 - rE / db;
  }
  if (cv < 0.0) {
    cv = 0.0;
  }
  else if (cv > 1.0) {
    cv = 1.0;
  }
  return cv;
}

/* ---------------------------------------------------------------- the PPTBF (§6.7) */

/* Whether the parameters belong to the class of the compile-time specialisation. */
bool pptbf_spec_ok(PptbfParams P, PptbfTiling T)
{
  bool ok = true;
#if PPTBF_SPEC_TILING >= 0
  ok = ok && T.base == PPTBF_SPEC_TILING;
#endif
#if !PPTBF_SPEC_RELAX
  ok = ok && T.nrelax == 0;
#endif
#if !PPTBF_SPEC_SUBDIV
  ok = ok && T.psi == 0.0;
#endif
  bool classic = !(P.bomb == 3 || P.bomb == 4);
#if !PPTBF_SPEC_CELLULAR
  ok = ok && !(classic && P.omega != 0.0);
#endif
#if PPTBF_SPEC_BOMB >= 0
  int fam = (P.bomb == 1 || P.bomb == 2) ? 1 : ((P.bomb == 3 || P.bomb == 4) ? P.bomb : 0);
  ok = ok && fam == PPTBF_SPEC_BOMB;
#endif
  return ok;
}

#if PPTBF_CELLS
/* D_c of every point and its Lp part, as the neighbour ordering computed them (before the
 * ordering overwrites its copy). */
struct PptbfCellDists {
  float d[PPTBF_MAXPTS];
  float n[PPTBF_MAXPTS];
};

/* The gradient in q of D_c (§4.6; cells spec §4): (1 - larp) grad Lp + larp grad max(e_x, e_y);
 * n = the Lp part of D_c at q. */
vec2 pptbf_cdist_grad(vec2 q, vec2 p, vec2 c, vec2 h, PptbfParams P, float n)
{
  vec2 dk = q - p;
  vec2 gl = vec2(0.0);
  if (n > 0.0) {
    if (dk.x != 0.0) {
      gl.x = sign(dk.x) * pow(abs(dk.x) / n, P.pw - 1.0);
    }
    if (dk.y != 0.0) {
      gl.y = sign(dk.y) * pow(abs(dk.y) / n, P.pw - 1.0);
    }
  }
  float denx = (dk.x < 0.0) ? (p.x - c.x) + h.x : (c.x + h.x) - p.x;
  float deny = (dk.y < 0.0) ? (p.y - c.y) + h.y : (c.y + h.y) - p.y;
  float ex = abs(dk.x) / denx;
  float ey = abs(dk.y) / deny;
  float dex = (dk.x < 0.0) ? -1.0 / denx : 1.0 / denx;
  float dey = (dk.y < 0.0) ? -1.0 / deny : 1.0 / deny;
  vec2 gm = (ex >= ey) ? vec2(dex, 0.0) : vec2(0.0, dey);
  return (1.0 - P.larp) * gl + P.larp * gm;
}

/* The per-cell outputs of the cell sigma0 = point k0 (cells spec): cell0 = (cell id, cell
 * position x, y, cell uv x), cell1 = (cell uv y, edge distance). The id hashes the two u32
 * arguments of sigma0's window seeding (U rule: pptbf_U), the position inverts §3.3 at the
 * seed position (canonical copy in the periodic mode), the cell uv and the edge distance are
 * in the evaluation frame, scaled by L = 2 max(h). */
void pptbf_cells(vec2 q, PptbfParams P, PptbfPoints S, PptbfCellDists CD, int k0,
                 out vec4 cell0, out vec2 cell1)
{
  vec2 p0 = S.p[k0];
  vec2 hp = PPTBF_HASHED(S, k0, p0);
  PPTBF_PRECISE float ax = hp.x * 12.0 + 7.0; /* the window seed's arguments (§5.1) */
  PPTBF_PRECISE float ay = hp.y * 12.0 + 1.0;
  uint ux = pptbf_U(ax);
  uint uy = pptbf_U(ay);
  float id = float((ux & 4095u) + 4096u * (uy & 4095u)); /* < 2^24: exact */
  PPTBF_EXACT float ca = cos(-P.alpha);
  PPTBF_EXACT float sa = sin(-P.alpha);
  PPTBF_EXACT float xr = ((hp.x - 100.0) / P.zoom) * P.sx;
  PPTBF_EXACT float yr = (hp.y - 100.0) / P.zoom;
  PPTBF_EXACT float X = xr * ca - yr * sa;
  PPTBF_EXACT float Y = xr * sa + yr * ca;
  vec2 h0 = S.h[k0];
  float L = 2.0 * max(h0.x, h0.y);
  float cu = 0.5 + (q.x - p0.x) / L;
  float cw = 0.5 + (q.y - p0.y) / L;
  /* edge: first-order distance to the bisectors D_k = D_0 of the squared distances */
  float D0 = CD.d[k0];
  vec2 g0 = pptbf_cdist_grad(q, p0, S.c[k0], h0, P, CD.n[k0]);
  float tmin = uintBitsToFloat(0x7F800000u); /* +inf */
  for (int k = 0; k < S.n; k++) {
    if (k != k0) {
      float Dk = CD.d[k];
      vec2 gk = pptbf_cdist_grad(q, S.p[k], S.c[k], S.h[k], P, CD.n[k]);
      vec2 g = 2.0 * (Dk * gk - D0 * g0);
      float nk = sqrt(g.x * g.x + g.y * g.y);
      if (nk > 0.0) {
        float t = (Dk * Dk - D0 * D0) / nk;
        if (t < tmin) { /* a NaN t is skipped, as n_k = 0 */
          tmin = t;
        }
      }
    }
  }
  float edge = (tmin < uintBitsToFloat(0x7F800000u)) ? max(0.0, tmin) / L : 0.0;
  cell0 = vec4(id, X - P.shift.x, Y - P.shift.y, cu);
  cell1 = vec2(cw, edge);
}
#endif

void pptbf_eval(vec2 uv, PptbfParams P, out float value, out float random PPTBF_CELL_PARAMS)
{
  int phi0 = pptbf_perm(0);
  vec2 q = pptbf_transform(uv, P, phi0);

  /* point process (§4) */
  PptbfTiling T = pptbf_tiling(P.tt);
#if PPTBF_PERIODIC
  T.per = P.per;
#endif
  if (!pptbf_spec_ok(P, T)) {
    value = uintBitsToFloat(0x7FC00000u); /* NaN: parameters outside the compiled class */
    random = value;
#if PPTBF_CELLS
    cell0 = vec4(value);
    cell1 = vec2(value);
#endif
    return;
  }
  PptbfPoints S = pptbf_points(q, T, P.jitter, phi0);

  /* neighbour ordering (§4.7) */
  float invpw = 1.0 / P.pw;
  float dd[PPTBF_MAXPTS];
  float nl[PPTBF_MAXPTS]; /* Lp part of D_c = the Lp part of the window distance r_N (§5.3) */
  for (int k = 0; k < S.n; k++) {
    vec2 dk = q - S.p[k];
    float n = pptbf_lp(dk.x, dk.y, P.pw, invpw);
    nl[k] = n;
    dd[k] = pptbf_cdist_n(n, dk.x, dk.y, S.p[k], S.c[k], S.h[k], P.larp);
  }
#if PPTBF_CELLS
  PptbfCellDists CD;
  for (int k = 0; k < S.n; k++) {
    CD.d[k] = dd[k];
    CD.n[k] = nl[k];
  }
#endif
  /* classical window with omega = 1 and coeff1 = 0 for the cells r >= 1: W_r = 0 + 0 * G = 0 for
   * every r >= 1 (G is clamped to [0, 1]), which adds 0 to wsum and skips the cell's features, so
   * only the nearest cell is needed (one selection pass, one window, one feature loop) */
  bool classic = !(P.bomb == 3 || P.bomb == 4); /* window weights used */
  float esig = exp(-1.0 * P.sigw);
  float cden = 1.0 - esig;
  float c1rest = (P.omega * (esig - esig)) / cden; /* coeff1 of the cells r >= 1 (cv = 0) */
  bool only0 = classic && c1rest == 0.0 && (1.0 - P.omega) == 0.0;
  int npp = only0 ? 1 : min(S.n, PPTBF_MAXNB);
  int sig[PPTBF_MAXNB];
  for (int r = 0; r < npp; r++) {
    int mu = 0;
    float dm = dd[0];
    for (int k = 1; k < S.n; k++) {
      if (dm > dd[k]) {
        mu = k;
        dm = dd[k];
      }
    }
    sig[r] = mu;
    dd[mu] = 100000.0;
  }
#if PPTBF_CELLS
  pptbf_cells(q, P, S, CD, sig[0], cell0, cell1);
#endif

  /* per-pixel constants */
  bool kernels = (PPTBF_HAS_SUM && (P.bomb == 1 || P.bomb == 2)) || (PPTBF_HAS_PRIO && P.bomb == 3) ||
                 (PPTBF_HAS_MAX && P.bomb == 4); /* feature kernels evaluated */
  float F = (P.winshape == 0) ? 1.5 : 1.0;
  if (P.tt >= 10) {
    F = F * 0.4;
  }
  float eF = exp(-2.0 * F);
  float invpf = 1.0 / P.pf;
  float pow2eta = pow(2.0, P.eta);
  float texp = 1.0 / (0.0001 + P.tau);
  float pifreq = PPTBF_PI * float(P.freq);
  float cphi = cos(P.phase);
  float sphi = sin(P.phase);
  float s_nofreq = pow(0.5 + 0.5 * cos(pifreq), texp); /* freq = 0: pifreq = 0 = (pi 0) sqrt(.) */
  float jdiv = float(max(P.jmax / 2, 1));

  float vv = 0.0;
  float wsum = 0.0;
  float prmax = -1.0;
  float mmax = -100.0;
  random = 0.0;

  /* the cellular window of the nearest cell (§5.4), before the cell loop: same inputs, no draws,
   * and the loop stays small */
  float cv0 = 1.0;
#if PPTBF_SPEC_CELLULAR
  if (classic && P.omega != 0.0) {
    int k0 = sig[0];
    vec2 p0 = S.p[k0];
    uint s0w = pptbf_window_seed(PPTBF_HASHED(S, k0, p0), phi0);
    float rho0 = 0.5 * pptbf_next(s0w) + 0.5;
    vec2 dq0 = q - p0;
    float rE0 = pptbf_len(dq0);
    if (!(rE0 < 0.0001)) {
      cv0 = pptbf_cellular(q, p0, k0, rE0, rho0, S, P);
    }
  }
#endif

  /* pass 1, the cells in neighbour order: window draws and weights (§5.1, §5.2); without feature
   * kernels the cell's feature is a constant and the cell is accumulated here; with kernels the
   * cells to evaluate (classic: W != 0; bombing 3, 4: all) are listed for pass 2 */
  int nlist = 0;
  int ntot = 0; /* pass-2 iterations: sum of max(J, 1) over the listed cells */
  int lk[PPTBF_MAXNB];
  int lj[PPTBF_MAXNB];
  float lw[PPTBF_MAXNB];
  for (int r = 0; r < npp; r++) {
    int kk = sig[r];
    vec2 p = S.p[kk];
    /* window draws (§5.1) */
    uint sw = pptbf_window_seed(PPTBF_HASHED(S, kk, p), phi0);
    float rho = 0.5 * pptbf_next(sw) + 0.5;
    float jr = float(P.jmax - P.jmin) * (0.5 * pptbf_next(sw) + 0.5);
    int J = P.jmin + int(jr);
    if (r == 0) {
      random = max(rho, 0.0); /* label probability (§6.6) = rho_0 */
    }

    float W = 0.0;
    if (classic) {
      /* classical window (§5.2) */
      vec2 dq = q - p;
      float rN = nl[kk];
      if (P.pw > 2.0) {
        rN = (P.pw - 2.0) * pptbf_max(abs(dq.x), abs(dq.y)) + (1.0 - (P.pw - 2.0)) * rN;
      }
      float G;
      if (P.winshape <= 1) {
        G = (exp(-2.0 * rN) - eF) / (1.0 - eF);
      }
      else if (P.winshape == 3) {
        G = (rN > F) ? 0.0 : 1.0;
      }
      else {
        G = 1.0 - rN / F;
      }
      if (G < 0.0) {
        G = 0.0;
      }
      else if (G > 1.0) {
        G = 1.0;
      }
      /* cellular window (§5.4, §5.5); skipped for omega = 0 (0 * cv; NaN cases only) */
      float coeff1 = c1rest;
      if (r == 0 && P.omega != 0.0) {
        coeff1 = (P.omega * (exp((cv0 - 1.0) * P.sigw) - esig)) / cden;
      }
      W = coeff1 + (1.0 - P.omega) * G;
      wsum = wsum + W;
    }
    if (kernels) {
      if (!classic || W != 0.0) { /* W = 0: W * feat = 0, the features need not be evaluated */
        lk[nlist] = kk;
        lj[nlist] = J;
        lw[nlist] = W;
        nlist++;
        ntot += max(J, 1);
      }
    }
    else if (classic && W != 0.0) {
      float feat = (P.bomb == 0 || P.bomb == 5) ? 1.0 : 0.0;
      if (J > 0) {
        feat = 1.0;
      }
      if (P.bomb == 1) {
        feat = 0.5 * feat + 0.5;
      }
      else if (P.bomb == 2) {
        feat = feat / jdiv;
      }
      if (P.bomb != 0) {
        feat = (feat * cphi) * cphi + ((1.0 - feat) * sphi) * sphi;
      }
      vv = vv + W * feat;
    }
  }

  /* pass 2, the feature kernels (§6.1 - §6.4) of the listed cells, in order, as one flat loop
   * over (cell, kernel): each invocation advances through its own cells (a SIMD rasteriser runs
   * the longest invocation's total instead of the sum over cells of the longest J; a cell with
   * J = 0 takes one iteration without a kernel) */
  int m = 0;
  int ik = 0;
  uint sf = 0u;
  vec2 p = vec2(0.0);
  vec2 c = vec2(0.0);
  vec2 h = vec2(0.0);
  float W = 0.0;
  int J = 0;
  float feat = 0.0;
  for (int it = 0; it < ntot; it++) {
    if (ik == 0) {
      int kk = lk[m];
      p = S.p[kk];
      c = S.c[kk];
      h = S.h[kk];
      W = lw[m];
      J = lj[m];
      sf = pptbf_feature_seed(PPTBF_HASHED(S, kk, p), phi0);
      feat = 0.0; /* bombing 1 - 4 */
    }
    if (ik < J) {
      float va = pptbf_next(sf);
      float pr = pptbf_next(sf) * 0.5 + 0.5;
      float dlx = pptbf_next(sf);
      float dly = pptbf_next(sf);
      float dg = pptbf_next(sf);
      float db = pptbf_next(sf);
      /* bombing 3: a kernel that cannot win the priority test is not evaluated */
      bool live = !(PPTBF_HAS_PRIO && P.bomb == 3 && !(prmax < pr));
      float lx = c.x + (dlx * 0.99) * h.x;
      float ly = c.y + (dly * 0.99) * h.y;
      lx = P.wc * p.x + (1.0 - P.wc) * lx;
      ly = P.wc * p.y + (1.0 - P.wc) * ly;
      float ddx = (q.x - lx) / h.x;
      float ddy = (q.y - ly) / h.y;
      float gam = P.theta * dg;
      float bsig = P.sigf * (1.0 + ((db + 1.0) / 2.0) * P.sigv);
      float xix;
      float xiy;
      if (P.theta == 0.0) {
        /* gamma = +-0: cos = 1, sin = +-0 */
        xix = ddx;
        xiy = ddy / pow2eta;
      }
      else {
        float cg = cos(-gam);
        float sg = sin(-gam);
        xix = ddx * cg + ddy * sg;
        xiy = ((-ddx) * sg + ddy * cg) / pow2eta;
      }
      float df = pptbf_norm(xix, xiy, P.pf, invpf);
      float d = df / (F / bsig);
      float w = 1.0 - d;
      if (w < 0.0) {
        w = 0.0;
      }
      float ed = exp(-d);
      if (PPTBF_HAS_PRIO && P.bomb == 3 && !(w > 0.0)) {
        live = false;
      }
      if (PPTBF_HAS_MAX && P.bomb == 4 && mmax >= ed * 1.01) {
        live = false; /* s * exp(-d) <= exp(-d) (s <= 1 + tiny): cannot exceed the maximum */
      }
      float s = s_nofreq;
      if (P.freq != 0) {
        float rad = sqrt(((xix * xix) * P.kappa) * P.kappa + xiy * xiy);
        s = pow(0.5 + 0.5 * cos(pifreq * rad), texp);
      }
      if (live) {
        if (PPTBF_HAS_SUM && P.bomb == 1) {
          float A = (va < 0.0) ? -0.25 + 0.75 * va : 0.25 + 0.75 * va;
          feat = feat + (s * A) * ed;
        }
        else if (PPTBF_HAS_SUM && P.bomb == 2) {
          feat = feat + s * ed;
        }
        else if (PPTBF_HAS_PRIO && P.bomb == 3) {
          if (s > 0.5) {
            prmax = pr;
            vv = (2.0 * (s - 0.5)) * ed;
          }
        }
        else if (PPTBF_HAS_MAX) {
          float mv = s * ed;
          if (mmax < mv) {
            vv = mv;
            mmax = mv;
          }
        }
      }
    }
    ik++;
    if (ik >= J) { /* the cell's last kernel: its feature value */
      if (P.bomb == 1) {
        feat = 0.5 * feat + 0.5;
      }
      else if (P.bomb == 2) {
        feat = feat / jdiv;
      }
      feat = (feat * cphi) * cphi + ((1.0 - feat) * sphi) * sphi; /* bombing != 0 */
      if (classic) {
        vv = vv + W * feat;
      }
      m++;
      ik = 0;
    }
  }
  if (classic && P.winshape == 0 && wsum > 0.0) {
    vv = vv / wsum;
  }
  if (!(vv >= 0.0)) { /* also NaN (0/0 of a degenerate cell) -> 0, whatever max() does here */
    vv = 0.0;
  }
  value = vv;
}
