// SPDX-License-Identifier: GPL-3.0-or-later
// PPTBF for Cycles OSL: accurate float32 elementary functions.
//
// Blender's OSL evaluates cos/sin/exp/pow with fast approximations (measured: exp up to
// 117 ULP, cos(1.57079625) = 2.83e-7 instead of 7.55e-8, pow up to 2.4e-5 relative). Where
// such errors move points or neighbour decisions (the rotation of the domain, per-pixel
// constants, the norms of the neighbour ordering and window) they visibly break the
// agreement with the reference (13 of 108 files below 99.9 %), so those use the functions
// below; the per-kernel feature math keeps the faster built-ins (no measurable effect, see
// docs/osl.md). +, -, *, /, sqrt and floor are IEEE float32 (correctly rounded, never
// fused), so the functions are built from those only: Cody-Waite argument reduction and
// the single-precision minimax polynomials of the Cephes library (S. L. Moshier;
// sinf/cosf/expf/logf), about 1 ULP, like the reference platform's functions (spec §9.7).

#ifndef PPTBF_MATH_H
#define PPTBF_MATH_H

// x * 2^n. The built-in exp2 is exact for integer arguments in [-126, 126] (it is a
// polynomial in the fraction, which is 0 there, plus an exponent shift; tested), and two
// factors cover the range the functions below need (|n| <= 252).
float pptbf_ldexp(float x, int n)
{
    if (n >= -126 && n <= 126)
        return x * exp2(float(n));
    int n1 = n / 2;
    return (x * exp2(float(n1))) * exp2(float(n - n1));
}

// sin and cos (Cephes sinf.c / cosf.c): |x| < 8192 with ~1 ULP.
void pptbf_sincos(float x_in, output float s, output float c)
{
    float x = fabs(x_in);
    int j = int(x * 1.27323954473516);     // 4/pi
    float y = float(j);
    if (j & 1) {
        j += 1;
        y += 1.0;
    }
    j = j & 7;
    float ssign = (x_in < 0.0) ? -1.0 : 1.0;
    float csign = 1.0;
    if (j > 3) {
        ssign = -ssign;
        csign = -csign;
        j -= 4;
    }
    if (j > 1)
        csign = -csign;
    float r = ((x - y * 0.78515625) - y * 2.4187564849853515625e-4) - y * 3.77489497744594108e-8;
    float z = r * r;
    float sp = ((-1.9515295891e-4 * z + 8.3321608736e-3) * z - 1.6666654611e-1) * z * r + r;
    float cp = ((2.443315711809948e-5 * z - 1.388731625493765e-3) * z + 4.166664568298827e-2) * z * z;
    cp = cp - 0.5 * z;
    cp = cp + 1.0;
    if (j == 1 || j == 2) {
        s = ssign * cp;
        c = csign * sp;
    } else {
        s = ssign * sp;
        c = csign * cp;
    }
}

float pptbf_cos(float x)
{
    float s, c;
    pptbf_sincos(x, s, c);
    return c;
}

float pptbf_sin(float x)
{
    float s, c;
    pptbf_sincos(x, s, c);
    return s;
}

// exp (Cephes expf.c), ~1 ULP.
float pptbf_exp(float x_in)
{
    if (!(x_in == x_in))
        return x_in;                    // NaN
    if (x_in > 88.7228394)
        return x_in * 1e38;             // +Inf (computed at run time: .oso cannot hold inf)
    if (x_in < -103.972084)
        return 0.0;
    float z = floor(1.44269504088896341 * x_in + 0.5);
    float x = x_in - z * 0.693359375;
    x = x - z * -2.12194440e-4;
    int n = int(z);
    z = x * x;
    float p = ((((1.9875691500e-4 * x + 1.3981999507e-3) * x + 8.3334519073e-3) * x
                + 4.1665795894e-2) * x + 1.6666665459e-1) * x + 5.0000001201e-1;
    p = p * z + x + 1.0;
    return pptbf_ldexp(p, n);
}

// 2^y: exact for integer y; otherwise 2^floor(y) * exp(frac(y) * ln 2).
float pptbf_exp2(float y)
{
    float fy = floor(y);
    if (!(fabs(fy) < 200.0))
        return pptbf_exp(y * 0.6931471805599453);
    float f = y - fy;
    float r = 1.0;
    if (f != 0.0)
        r = pptbf_exp(f * 0.6931471805599453);
    return pptbf_ldexp(r, int(fy));
}

// Natural logarithm (Cephes logf.c polynomial) of a finite x > 0, ~1 ULP. x = m * 2^e with
// e = round(log2(x)) from the built-in log2 (a guess; its error, < 1e-6, only moves m a
// hair outside [sqrt(1/2), sqrt(2)], where the polynomial is still accurate) and
// m = x * 2^-e exactly; then log(x) = log(1 + (m - 1)) + e ln 2 (m - 1 exact, Sterbenz).
float pptbf_log(float x_in)
{
    if (!(x_in > 0.0))
        return (x_in - 2.0) * 3e38;     // -Inf (only ever called with x > 0)
    int e = int(floor(log2(x_in) + 0.5));
    float x = pptbf_ldexp(x_in, -e) - 1.0;
    float z = x * x;
    float y = ((((((((7.0376836292e-2 * x - 1.1514610310e-1) * x + 1.1676998740e-1) * x
                    - 1.2420140846e-1) * x + 1.4249322787e-1) * x - 1.6668057665e-1) * x
                 + 2.0000714765e-1) * x - 2.4999993993e-1) * x + 3.3333331174e-1) * x * z;
    float fe = float(e);
    y = y + -2.12194440e-4 * fe;
    y = y + -0.5 * z;
    z = x + y;
    z = z + 0.693359375 * fe;
    return z;
}

// x^y for x >= 0 (the kernel only raises |.|, s in [0, 1] and 2 to a power).
float pptbf_pow(float x, float y)
{
    if (y == 0.0)
        return 1.0;
    if (x == 1.0)
        return 1.0;
    if (y == 1.0)
        return x;
    if (x == 0.0)
        return (y > 0.0) ? 0.0 : (2.0 - y) * 3e38;   // +Inf
    if (x == 2.0)
        return pptbf_exp2(y);
    return pptbf_exp(y * pptbf_log(x));
}

#endif  // PPTBF_MATH_H
