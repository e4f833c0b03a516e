// SPDX-License-Identifier: GPL-3.0-or-later
// PPTBF for Cycles OSL: integer helpers, PRNG and value noise (spec §0.2, §2, §9.1-§9.3).
//
// OSL has only a 32-bit *signed* int whose overflow is not guaranteed to wrap, so no
// expression below ever leaves [-2^31, 2^31):
//  - every hash argument only matters modulo 1024 (phi(n) = perm[n mod 1024] for every int32 n
//    on the reference, §2.2/§9.2, and 2^32 is a multiple of 1024), so seeding works on
//    `n & 1023` (two's-complement AND = mathematical mod 1024, also for negative n);
//  - the u32 PRNG state s is kept as two 16-bit limbs s = sh*65536 + sl (§9.3) and the
//    multiplication by 0xB5262C85 is done limb-wise with all partial products < 2^31;
//  - float -> u32 conversions follow the reference rule U(a) (§9.1) and return the u32 bit
//    pattern as an int (0xFFFFFFFF = -1).
// The permutation table P (int[1024]) and noise table T (float[1024]) are passed explicitly
// (OSL has no global arrays; they are declared in the shader body by pptbf_tables.h).

#ifndef PPTBF_RNG_H
#define PPTBF_RNG_H

#include "pptbf_math.h"

// Array index i clamped to [0, n - 1]. The identity on every index the shader forms; written
// where the JIT cannot otherwise prove an index in range, so that it drops OSL's per-access
// range check (a compare, a branch and an error call per access; docs/osl.md "Speed").
#define PPTBF_IX(i, n) min(max((i), 0), (n) - 1)

#define PPTBF_PI_F 3.14159274
#define PPTBF_TWO_PI_F 6.28318548

// U(a): float -> u32 as the reference (Mesa llvmpipe, AVX-512) converts, bit pattern as int.
// trunc(a) for -1 < a < 2^32, 0xFFFFFFFF (-1) for a <= -1, a >= 2^32 and NaN.
int pptbf_u32(float a)
{
    if (a > -1.0 && a < 2147483648.0)
        return (a < 0.0) ? 0 : int(a);
    if (a >= 2147483648.0 && a < 4294967296.0)
        return int(a - 4294967296.0);   // exact: a is an integer-valued float here
    return -1;                          // a <= -1, a >= 2^32, NaN
}

// Unsigned remainder of the 32-bit pattern of n by d > 0 (the reference's int %, §9.2).
int pptbf_urem(int n, int d)
{
    if (n >= 0)
        return n % d;
    int m = n % d;                      // C remainder, in (-d, 0]
    if (m < 0)
        m += d;                         // n mod d (mathematical)
    int t = 65536 % d;
    t = (t * t) % d;                    // 2^32 mod d (d < 46341)
    return (m + t) % d;
}

// phi(n) = perm[n mod 1024] (§2.2; valid for every int32 n on the reference).
int pptbf_phi(int perm[1024], int n)
{
    return perm[n & 1023];
}

// seeding(a, b, 0) (§2.3) -> state limbs. a, b are u32 bit patterns held in ints.
void pptbf_seed(int perm[1024], int a, int b, output int sh, output int sl)
{
    int am = a & 1023;
    int bm = b & 1023;
    int pc = perm[0];                                        // phi(c), c = 0
    int A = perm[(am + perm[(bm + pc) & 1023]) & 1023];
    int B = perm[(3 * am + perm[(4 * bm + pc) & 1023]) & 1023];
    int s = A + 32768 * B;                                // < 2^25
    sh = s >> 16;
    sl = s & 65535;
}

// next() (§2.4): s <- s * 0xB5262C85 mod 2^32 in 16-bit limbs, r = fl(fl(s)/2^32 * 2 - 1).
float pptbf_next(output int sh, output int sl)
{
    int L = sl * 11397;                                   // sl * a_l < 2^30
    int c = ((sl & 255) * 46374 + (((sl >> 8) * 46374) & 255) * 256) & 65535;  // sl*a_h mod 2^16
    int X = (sh * 11397 + c + (L >> 16)) & 65535;         // < 2^31 before the mask
    sh = X;
    sl = L & 65535;
    float fs = float(sh) * 65536.0 + float(sl);           // exact product, one RNE rounding
    return (fs / 4294967296.0) * 2.0 - 1.0;
}

// Float32 product v * c where c is a real constant given as c_hi + c_lo (c_hi = fl(c)),
// rounded once: reproduces the host's fl(v * c) computed in double (§1.2) without double
// arithmetic (Dekker's exact product; needs unfused IEEE float ops, which OSL has).
float pptbf_host_mul(float v, float c_hi, float c_lo)
{
    float p = v * c_hi;
    float t = v * 4097.0;
    float vh = t - (t - v);
    float vl = v - vh;
    float u = c_hi * 4097.0;
    float ch = u - (u - c_hi);
    float cl = c_hi - ch;
    float e = ((vh * ch - p) + vh * cl + vl * ch) + vl * cl;   // v*c_hi - p, exact
    return p + (e + v * c_lo);
}

// Value noise (§2.5).
float pptbf_inoise(int perm[1024], float T[1024], int i, int j)
{
    return T[(perm[i & 1023] + 3 * perm[j & 1023] + 5 * perm[0]) & 1023];
}

float pptbf_mix(float p, float q, float w)
{
    return p + w * (q - p);   // the reference's mix (llvmpipe), not p*(1-w)+q*w
}

float pptbf_cnoise2d(int perm[1024], float T[1024], float x_in, float y_in)
{
    int i = int(floor(x_in));
    float x = x_in - float(i);
    int j = int(floor(y_in));
    float y = y_in - float(j);
    float tx = (x * x) * (3.0 - 2.0 * x);
    float ty = (y * y) * (3.0 - 2.0 * y);
    float a0 = pptbf_mix(pptbf_inoise(perm, T, i, j), pptbf_inoise(perm, T, i, j + 1), ty);
    float a1 = pptbf_mix(pptbf_inoise(perm, T, i + 1, j), pptbf_inoise(perm, T, i + 1, j + 1), ty);
    return pptbf_mix(a0, a1, tx);
}

// Value noise of the periodic mode: the lattice indices are wrapped, o + ((i - o) mod L)
// (evaluator._cnoise2d with wrap = (L, ox, oy)); the weights use the unwrapped fraction.
int pptbf_wrap_l(int n, int p, int o)
{
    int m = (n - o) % p;
    if (m < 0)
        m += p;
    return o + m;
}

float pptbf_cnoise2d_wrap(int perm[1024], float T[1024], float x_in, float y_in, int L, int ox,
                          int oy)
{
    int i = int(floor(x_in));
    float x = x_in - float(i);
    int j = int(floor(y_in));
    float y = y_in - float(j);
    float tx = (x * x) * (3.0 - 2.0 * x);
    float ty = (y * y) * (3.0 - 2.0 * y);
    int i0 = pptbf_wrap_l(i, L, ox), i1 = pptbf_wrap_l(i + 1, L, ox);
    int j0 = pptbf_wrap_l(j, L, oy), j1 = pptbf_wrap_l(j + 1, L, oy);
    float a0 = pptbf_mix(pptbf_inoise(perm, T, i0, j0), pptbf_inoise(perm, T, i0, j1), ty);
    float a1 = pptbf_mix(pptbf_inoise(perm, T, i1, j0), pptbf_inoise(perm, T, i1, j1), ty);
    return pptbf_mix(a0, a1, tx);
}

// GLSL acos as Mesa evaluates it (§5.4.1): fixed polynomial, float32 constants.
float pptbf_acos(float x)
{
    float ax = fabs(x);
    float sg = (x > 0.0) ? 1.0 : ((x < 0.0) ? -1.0 : 0.0);
    float t = 0.0813246295 + ax * -0.0236331802;
    t = -0.21460183 + ax * t;
    t = 1.57079637 + ax * t;
    float r = 1.57079637 - sqrt(1.0 - ax) * t;
    return 1.57079637 - sg * r;
}

// clamp(x, -1, 1) keeping NaN.
float pptbf_clamp11(float x)
{
    float r = x;
    if (r < -1.0)
        r = -1.0;
    if (r > 1.0)
        r = 1.0;
    return r;
}

#endif  // PPTBF_RNG_H
