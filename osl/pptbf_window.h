// SPDX-License-Identifier: GPL-3.0-or-later
// PPTBF for Cycles OSL: window functions (spec §5): norm mapping, cellular window
// (polar sector, boundary walk, polygon / chamfer / Bezier distances).

#ifndef PPTBF_WINDOW_H
#define PPTBF_WINDOW_H

#include "pptbf_pointprocess.h"

// §5.3 norm of (dx, dy) with exponent p, blended towards L-infinity for p > 2.
// fast = 1: the built-in pow (used per feature kernel, see pptbf_math.h).
float pptbf_norm(float dx, float dy, float p, int fast)
{
    float ax = fabs(dx), ay = fabs(dy);
    float m = (ax > ay) ? ax : ay;
    if (p == 3.0)
        return m;              // 1*max + 0*Lp (Lp finite)
    float n;
    if (p == 2.0)
        n = sqrt(ax * ax + ay * ay);
    else if (p == 1.0)
        n = ax + ay;
    else if (fast)
        n = pow(pow(ax, p) + pow(ay, p), 1.0 / p);
    else
        n = pptbf_pow(pptbf_pow(ax, p) + pptbf_pow(ay, p), 1.0 / p);
    if (p > 2.0)
        n = (p - 2.0) * m + (1.0 - (p - 2.0)) * n;
    return n;
}

// pptbf_norm(dx, dy, p, 0) given lp = pptbf_pnorm(dx, dy, p) (the same expressions: p = 2,
// 1 and other p <= 2 are the pure power norm, p = 3 the maximum, other p > 2 the blend).
float pptbf_norm_lp(float dx, float dy, float p, float lp)
{
    if (p == 3.0) {
        float ax = fabs(dx), ay = fabs(dy);
        return (ax > ay) ? ax : ay;
    }
    float n = lp;
    if (p > 2.0) {
        float ax = fabs(dx), ay = fabs(dy);
        float m = (ax > ay) ? ax : ay;
        n = (p - 2.0) * m + (1.0 - (p - 2.0)) * n;
    }
    return n;
}

// nearest(z) == s0 (§5.4.2: argmin over all nc points of D_c(z, .; norm 2, lam), lowest index
// on ties), with an early exit as soon as another point wins. s0: point (ox, oy), cell
// (ocx, ocy, ohx, ohy), index oid; the other points in the dense arrays c*[0..ncand-1]
// (cid: their indices), tested from j1 (>= 0: the likeliest winner, see pptbf_celldist) on.
// Pruning (prune != 0, 0 <= lam <= 1; candidates sorted by cdist = |p_k - p_s0|, -1: no
// lower bound for this point, always tested): for a point strictly inside its own cell
// rectangle the border distances in e_x, e_y are in (0, 2h], so e >= |z - p_k|_inf / (2 h_max)
// >= |z - p_k| / (2 sqrt 2 H) and D_c(z, p_k) >= c2 |z - p_k| >= c2 (cdist_k - |z - p_s0|)
// with c2 = (1 - lam) + lam / (2 sqrt 2 H) (H: largest half-size of the candidates; the
// triangle inequality). Once cdist_k > d0 / c2 + |z - p_s0| (plus a relative margin of
// 1e-5, far above float32 rounding) neither this nor any later candidate can win.
// (Array indices are clamped, PPTBF_IX: see pptbf_rng.h.)
int pptbf_is_nearest(float zx, float zy, float ox, float oy, float ocx, float ocy, float ohx,
                     float ohy, int oid, int j1, float cpx[36], float cpy[36], float ccx[36],
                     float ccy[36], float chx[36], float chy[36], int cid[36], float cdist[36],
                     int ncand, float lam, int prune, float c2)
{
    float d0 = 0.0;
    float lim = 0.0;
    for (int it = 0; it < 38; it++) {
        int j = it - 2;     // -2: s0, -1: j1, then the candidates in order
        if (j >= ncand)
            break;
        float x2 = ox, y2 = oy, cx = ocx, cy = ocy, hx = ohx, hy = ohy;
        int jj = PPTBF_IX((j == -1) ? j1 : j, 36);
        if (j == -1 && j1 < 0)
            continue;
        if (j >= 0) {
            if (prune && cdist[jj] > lim)
                return 1;
            if (j == j1)
                continue;
        }
        if (j >= -1) {
            x2 = cpx[jj];
            y2 = cpy[jj];
            cx = ccx[jj];
            cy = ccy[jj];
            hx = chx[jj];
            hy = chy[jj];
        }
        float dk = pptbf_dc(zx, zy, x2, y2, cx, cy, hx, hy, 2.0, lam);
        if (j == -2) {
            d0 = dk;
            if (prune) {
                float rx = zx - ox, ry = zy - oy;
                float rz = sqrt(rx * rx + ry * ry);
                lim = ((d0 / c2 + rz) * 1.00001 + 1e-6) * 1.00001;
            }
        } else if (dk < d0 || (dk == d0 && cid[jj] < oid)) {
            return 0;
        }
    }
    return 1;
}

// rho(theta) (§5.4.2): distance from the point s0 to the border of its cell along
// (ct, st) = (cos theta, sin theta), by a walk and a bisection. Written as one loop with a
// single nearest() call (OSL inlines every call site).
// Ray bound (fast != 0; docs/osl.md "Culling"): with u = (z0 - o)/|z0 - o| the direction of
// the walk and a test point z = o + t u + s u_perp, no candidate can beat s0 while
// 0 <= t < Tlo and |s| <= Sb: such tests are answered without nearest(). Per candidate j,
// Tlo_j = cnm[j] / (s0c - (cgx[j], cgy[j]).u + cdn[j]) (cellular(), below); Tlo is their
// minimum (times 1 - 1e-4) and j1 the candidate that gives it (tested first). With sorted
// candidates, no candidate after j can go below tra * cdist[j] - trb.
float pptbf_celldist(float ct, float st, float ox, float oy, float ocx, float ocy, float ohx,
                     float ohy, int oid, float cpx[36], float cpy[36], float ccx[36],
                     float ccy[36], float chx[36], float chy[36], int cid[36], float cdist[36],
                     int ncand, float lam, int prune, float c2, int fast, float Tcap, float Sb,
                     float ulpC, float sg0, float sg1, float sgl, float sgr, float sgb,
                     float sgt, float tra0, float tra1, float trb0, float trb1, float L0c,
                     float cgx[36], float cgy[36], float cnm[36], float cdn[36], float clk[36])
{
    float z0x = ox + 0.1 * ct, z0y = oy + 0.1 * st;
    float Tlo = 0.0;
    int j1 = -1;
    float ux = 0.0, uy = 0.0;
    if (fast) {
        float wx = z0x - ox, wy = z0y - oy;
        float wl = sqrt(wx * wx + wy * wy);
        ux = wx / wl;
        uy = wy / wl;
        // slope of D_0 along u (lam > 0; sg1 = 0 for lam = 0): (1 - lam) + lam max(|u_x| / W_x,
        // |u_y| / W_y), the widths on the side the walk goes to; plus its margin.
        float sigma = 0.0;
        if (sg1 != 0.0) {
            float ex = fabs(ux) / ((ux < 0.0) ? sgl : sgr);
            float ey = fabs(uy) / ((uy < 0.0) ? sgb : sgt);
            sigma = sg0 + sg1 * ((ex > ey) ? ex : ey);
        }
        float s0c = sigma * 1.00002;
        float tra = tra0 / (tra1 + sigma), trb = trb0 / (tra1 + sigma) + trb1;
        float Tb = Tcap, T2 = Tcap;   // smallest and second smallest bound
        for (int j = 0; j < 36; j++) {
            if (j >= ncand)
                break;
            if (prune && tra * cdist[j] - trb >= T2) {
                float tr = tra * cdist[j] - trb;     // this and every later candidate
                if (tr < T2)
                    T2 = tr;
                break;
            }
            float nm = cnm[j];
            if (!(nm > 0.0)) {
                Tb = 0.0;
                j1 = j;
                break;
            }
            float den = (s0c - (cgx[j] * ux + cgy[j] * uy)) + cdn[j];
            if (den > 0.0 && nm < T2 * den) {
                float L = nm / den;
                if (L < Tb) {
                    T2 = Tb;
                    Tb = L;
                    j1 = j;
                } else if (L < T2) {
                    T2 = L;
                }
            }
        }
        // lam > 0: one Newton step for the candidate j1 of the smallest bound t1 = Tb. Its
        // phi(t) = D_k(o + t u) - D_0 is convex, so phi(t) >= phi(t1) + g (t - t1) for t >= t1
        // and any g below the right derivative at t1: with the margins on phi(t1) and g,
        // phi stays positive up to t2 = t1 + phi_lo / (-g_lo).
        if (sg1 != 0.0 && Tb > 0.0 && Tb < T2 && j1 >= 0) {
            int jj = PPTBF_IX(j1, 36);
            float lam1 = sg1, l1 = sg0;
            float t1 = Tb;
            float x2 = cpx[jj], y2 = cpy[jj];
            float dx1 = t1 * ux - (x2 - ox), dy1 = t1 * uy - (y2 - oy);
            float lp1 = sqrt(dx1 * dx1 + dy1 * dy1);
            float wlx = (x2 - ccx[jj]) + chx[jj], wrx = (ccx[jj] + chx[jj]) - x2;
            float wby = (y2 - ccy[jj]) + chy[jj], wty = (ccy[jj] + chy[jj]) - y2;
            float ex1 = fabs(dx1) / ((dx1 < 0.0) ? wlx : wrx);
            float ey1 = fabs(dy1) / ((dy1 < 0.0) ? wby : wty);
            // right slope of the larger term (a zero difference: the smaller one-sided slope)
            float sx = (dx1 < 0.0) ? -ux / wlx : ux / wrx;
            if (dx1 == 0.0)
                sx = -fabs(ux) / ((wlx < wrx) ? wlx : wrx);
            float sy = (dy1 < 0.0) ? -uy / wby : uy / wty;
            if (dy1 == 0.0)
                sy = -fabs(uy) / ((wby < wty) ? wby : wty);
            float e1 = ex1, se = sx;
            if (ey1 > ex1) {
                e1 = ey1;
                se = sy;
            }
            float dk1 = l1 * lp1 + lam1 * e1;
            float Lk = clk[jj], L0 = L0c;
            float phi = (dk1 - sigma * t1)
                - (((1e-5 * (dk1 + sigma * t1) + (Lk + L0) * (Sb + 4.0 * ulpC)) + 1e-6)
                   + 4.0 * ulpC * (l1 + lam1 * fabs(se)));
            float g = (l1 * ((ux * dx1 + uy * dy1) / lp1) + lam1 * se) - sigma;
            g = g - 1e-5 * ((l1 + lam1 * fabs(se) + sigma) + (Lk + sigma));
            if (phi > 0.0 && lp1 > 0.0) {
                float t2 = Tcap;
                if (g < 0.0)
                    t2 = t1 + phi / (-g);
                Tb = (t2 < T2) ? t2 : T2;
            }
        }
        Tlo = Tb * 0.9999;
    }
    float ds = 0.2;
    float zx = z0x, zy = z0y, vx = 0.0, vy = 0.0;
    float inx = 0.0, iny = 0.0, outx = 0.0, outy = 0.0;
    int count = 0;
    int phase = 0;       // 0: start a walk with step ds, 1: walking, 2: bisection
    int nb = 0;
    while (phase != 3) {
        if (phase == 0) {
            zx = z0x;
            zy = z0y;
            vx = ox - zx;
            vy = oy - zy;
            float d = sqrt(vx * vx + vy * vy);
            if (d < 0.001)
                return 0.0;
            vx = vx * (ds / d);
            vy = vy * (ds / d);
            vx = -vx;
            vy = -vy;
            count = 0;
            phase = 1;
        }
        float tx, ty;
        if (phase == 1) {
            zx = zx + vx;
            zy = zy + vy;
            tx = zx;
            ty = zy;
        } else {
            tx = (inx + outx) / 2.0;
            ty = (iny + outy) / 2.0;
        }
        int inside = 1;
        float tw = (tx - ox) * ux + (ty - oy) * uy;
        float sw = (ty - oy) * ux - (tx - ox) * uy;
        if (!(tw >= 0.0 && fabs(sw) <= 0.5 * Sb && tw + 4.0 * ulpC < Tlo))
            inside = pptbf_is_nearest(tx, ty, ox, oy, ocx, ocy, ohx, ohy, oid, j1, cpx, cpy,
                                      ccx, ccy, chx, chy, cid, cdist, ncand, lam, prune, c2);
        if (phase == 1) {
            count += 1;
            if (!inside || count == 100) {
                ds = ds / 2.0;
                if (count == 100 && ds >= 0.01) {
                    phase = 0;
                } else {
                    inx = zx - vx; iny = zy - vy;
                    outx = zx; outy = zy;
                    phase = 2;
                    nb = 0;
                }
            }
        } else {
            if (inside) {
                inx = tx; iny = ty;
            } else {
                outx = tx; outy = ty;
            }
            nb += 1;
            if (nb == 5)
                phase = 3;
        }
    }
    float ex = ox - (inx + outx) / 2.0, ey = oy - (iny + outy) / 2.0;
    return sqrt(ex * ex + ey * ey);
}

// ray(O, u; A, B) (§5.4.3, kernel interTriangle), with (O - A) given as (oax, oay).
float pptbf_ray(float oax, float oay, float ux, float uy, float ax, float ay, float bx, float by)
{
    float ex = bx - ax, ey = by - ay;
    float l = sqrt(ex * ex + ey * ey);
    ex = ex / l;
    ey = ey / l;
    return (ex * oay - ey * oax) / (ux * ey - uy * ex);
}

// 1 where the kernel's ray() is 0/0 (spec §9.5: NaN there, the pixel 0, docs/reference.md): a
// zero-length edge AB, or u parallel to it with O on its line. OSL's x/0 = 0 would make it finite.
int pptbf_ray_undefined(float oax, float oay, float ux, float uy, float ax, float ay, float bx,
                        float by)
{
    float ex = bx - ax, ey = by - ay;
    float l = sqrt(ex * ex + ey * ey);
    if (l == 0.0)
        return 1;
    ex = ex / l;
    ey = ey / l;
    return ((ux * ey - uy * ex) == 0.0 && (ex * oay - ey * oax) == 0.0) ? 1 : 0;
}

float pptbf_len(float x, float y)
{
    return sqrt(x * x + y * y);
}

// §5.4 cellular window value cv0 of the nearest point s0 = ord[0] for the evaluation point q.
float pptbf_cellular(float qx, float qy, float rho0, float arity, float lc, float lam,
                     int ord[36], int nc, float px[36], float py[36], float qcx[36],
                     float qcy[36], float qhx[36], float qhy[36])
{
    int s0 = PPTBF_IX(ord[0], 36);
    float ox = px[s0], oy = py[s0];
    float dx = qx - ox, dy = qy - oy;
    float rE = sqrt(dx * dx + dy * dy);
    if (rE < 0.0001)
        return 1.0;
    float ocx = qcx[s0], ocy = qcy[s0], ohx = qhx[s0], ohy = qhy[s0];
    // The other points (candidates of the nearest-point tests) in dense arrays; for more than
    // 12 points sorted by cdist = |p_k - p_s0| (for the pruning of pptbf_is_nearest; the
    // order of the tests does not change their result).
    int ncand = nc - 1;
    int sorted = (nc > 12);
    float cpx[36], cpy[36], ccx[36], ccy[36], chx[36], chy[36], cdist[36];
    int cid[36];
    float H = 0.0;
    int allin = 1;       // lam != 0: every candidate strictly inside its own cell
    float key[36];
    int perm[36];
    for (int r = 1; r < 36; r++) {
        if (r >= nc)
            break;
        int k = PPTBF_IX(ord[r], 36);
        float ex = px[k] - ox, ey = py[k] - oy;
        float dk = sqrt(ex * ex + ey * ey);
        if (lam != 0.0) {
            if ((px[k] - qcx[k]) + qhx[k] > 0.0 && (qcx[k] + qhx[k]) - px[k] > 0.0
                && (py[k] - qcy[k]) + qhy[k] > 0.0 && (qcy[k] + qhy[k]) - py[k] > 0.0) {
                float hm = (qhx[k] > qhy[k]) ? qhx[k] : qhy[k];
                if (hm > H)
                    H = hm;
            } else {
                allin = 0;
                if (sorted)
                    dk = -1.0;     // no bound for this point: always tested
            }
        }
        int pos = r - 1;
        if (sorted) {
            while (pos > 0 && key[PPTBF_IX(pos - 1, 36)] > dk) {
                int pm = PPTBF_IX(pos - 1, 36), pp = PPTBF_IX(pos, 36);
                key[pp] = key[pm];
                perm[pp] = perm[pm];
                pos -= 1;
            }
        }
        pos = PPTBF_IX(pos, 36);
        key[pos] = dk;
        perm[pos] = k;
    }
    for (int j = 0; j < 36; j++) {
        if (j >= ncand)
            break;
        int k = PPTBF_IX(perm[j], 36);
        cpx[j] = px[k];
        cpy[j] = py[k];
        ccx[j] = qcx[k];
        ccy[j] = qcy[k];
        chx[j] = qhx[k];
        chy[j] = qhy[k];
        cid[j] = k;
        cdist[j] = key[j];
    }
    // (the bound costs a sqrt per test: only worth it for the larger point sets)
    int prune = sorted && ((lam == 0.0) || (lam > 0.0 && lam <= 1.0 && H > 0.0));
    float c2 = 1.0;
    if (lam != 0.0 && prune)
        c2 = (1.0 - lam) + lam / (2.82842712 * H);

    // Ray bounds of the walks (docs/osl.md "Culling"). Test points z = o + t u + s u_perp
    // (u the walk direction, 0 <= t <= Tcap, |s| <= Sb), a = p_k - o, M above every float32
    // error of the two distances (relative 1e-5, input rounding 4 ulp(C)).
    //  lam = 0: D_k^2 - D_0^2 = |a|^2 - 2 w.a >= |a|^2 - 2 t u.a - 2 Sb |a|, and D_k >= D_0 + M
    //   holds when t (2 u.a + 2 M) <= |a|^2 - 2 Sb |a| - 2 M Sb - M^2.
    //  0 < lam <= 1, s0 and the candidate strictly inside their cells: D_k is convex along the
    //   ray, D_0 = sigma t on it (sigma from the widths of s0's cell on the side u points
    //   to); D_k(o + t u) >= D_k(o) + t g.u (g.u <= the right derivative at 0), both are
    //   Lipschitz with L = (1 - lam) + lam / W_min, so D_k(z) - D_0(z) >= D_k(o) -
    //   t (sigma - g.u) - (L_k + L_0) |s|, positive beyond the margins while
    //   t < (D_k(o) (1 - 2e-5) - (L_k + L_0)(Sb + 4 ulp C) - 1e-6) /
    //         (sigma (1 + 2e-5) - g.u + 1e-5 (|g_x| + |g_y| + L_k)).
    float Tcap = 4.0;
    float ulpC = (((fabs(ox) > fabs(oy)) ? fabs(ox) : fabs(oy)) + Tcap + 2.0) * 1.1920929e-7;
    float Sb = 16.0 * ulpC;
    float cgx[36], cgy[36], cnm[36], cdn[36], clk[36];
    float L0 = 0.0;
    float sg0 = 0.0, sg1 = 0.0;
    float sgl = ((ox - ocx) + ohx), sgr = ((ocx + ohx) - ox);
    float sgb = ((oy - ocy) + ohy), sgt = ((ocy + ohy) - oy);
    float tra0 = 0.0, tra1 = 1.0, trb0 = 0.0, trb1 = 0.0;
    int fast = 0;
    if (lam == 0.0) {
        fast = 1;
        // generic bound (sorted): D_k >= cdist - |w| > |w| + M while
        // t < (cdist (1 - 1e-5) - 2e-5 Tcap - 4 ulpC) / 2 - Sb
        tra0 = 0.5 * (1.0 - 1e-5);
        trb1 = (1e-5 * Tcap + 2.0 * ulpC) + Sb;
        for (int j = 0; j < 36; j++) {
            if (j >= ncand)
                break;
            float ax = cpx[j] - ox, ay = cpy[j] - oy;
            float cd = cdist[j];
            float M = 1e-5 * (cd + 2.0 * Tcap) + 4.0 * ulpC;
            cgx[j] = -2.0 * ax;
            cgy[j] = -2.0 * ay;
            cdn[j] = 2.0 * M;
            cnm[j] = (ax * ax + ay * ay) - 2.0 * Sb * cd - (2.0 * M * Sb + M * M);
        }
    } else if (lam > 0.0 && lam <= 1.0 && allin && sgl > 0.0 && sgr > 0.0 && sgb > 0.0
               && sgt > 0.0) {
        fast = 1;
        float l1 = 1.0 - lam;
        float w0 = sgl;
        if (sgr < w0) w0 = sgr;
        if (sgb < w0) w0 = sgb;
        if (sgt < w0) w0 = sgt;
        L0 = l1 + lam / w0;
        float wmin = 1e30;
        for (int j = 0; j < 36; j++) {
            if (j >= ncand)
                break;
            float x2 = cpx[j], y2 = cpy[j];
            float wl = (x2 - ccx[j]) + chx[j], wr = (ccx[j] + chx[j]) - x2;
            float wb = (y2 - ccy[j]) + chy[j], wt = (ccy[j] + chy[j]) - y2;
            float wm = wl;
            if (wr < wm) wm = wr;
            if (wb < wm) wm = wb;
            if (wt < wm) wm = wt;
            if (wm < wmin) wmin = wm;
            float Lk = l1 + lam / wm;
            float ax = x2 - ox, ay = y2 - oy;
            float la = sqrt(ax * ax + ay * ay);
            // e_x(t) = |t u_x - a_x| / (width on its side): value |a_x| / wsx at t = 0, slope
            // sx u_x (a_x > 0: -1 / wl, else 1 / wr; lower than the right derivative for
            // a_x = 0). Either term alone is a convex minorant of max(e_x, e_y): take the
            // larger at t = 0 (reciprocals: 1 ulp, inside the margins).
            float wsx = (ax > 0.0) ? wl : wr, wsy = (ay > 0.0) ? wb : wt;
            float rsx = 1.0 / wsx, rsy = 1.0 / wsy, rla = 1.0 / la;
            float ex0 = fabs(ax) * rsx, ey0 = fabs(ay) * rsy;
            float gx = l1 * ((-ax) * rla), gy = l1 * ((-ay) * rla);
            float e0 = ex0;
            if (ex0 >= ey0) {
                gx = gx + lam * ((ax > 0.0) ? -rsx : rsx);
            } else {
                e0 = ey0;
                gy = gy + lam * ((ay > 0.0) ? -rsy : rsy);
            }
            float dko = l1 * la + lam * e0;
            cgx[j] = gx;
            cgy[j] = gy;
            cdn[j] = 1e-5 * ((fabs(gx) + fabs(gy)) + Lk);
            cnm[j] = (dko * (1.0 - 2e-5) - (Lk + L0) * (Sb + 4.0 * ulpC)) - 1e-6;
            clk[j] = Lk;
            if (!(la > 0.0 && wm > 0.0))
                cnm[j] = 0.0;
        }
        sg0 = l1;
        sg1 = lam;
        // generic bound (sorted; needs c2 from all candidates strictly inside): D_k >=
        // c2 (cdist - t - Sb) and D_0 <= sigma t + L0 Sb, with the float errors:
        // t < (c2 cdist (1 - 1e-5) - c2 Sb - L0 Sb (1 + 1e-5) - 2 (Lmax + L0) ulpC) /
        //     ((c2 + sigma) (1 + 1e-5)), i.e. tra * cdist - trb.
        float Lmax = l1 + lam / wmin;
        tra0 = (c2 * (1.0 - 1e-5)) / 1.00001;
        tra1 = c2;
        trb0 = ((c2 * Sb + L0 * Sb * 1.00001) + 2.0 * (Lmax + L0) * ulpC) / 1.00001;
    }

    float ux = dx / rE, uy = dy / rE;
    float aq = pptbf_acos(pptbf_clamp11(ux));
    if (uy < 0.0)
        aq = PPTBF_TWO_PI_F - aq;
    // Delta = 2 pi_f / 2^U(arity + 0.5), 2^n exact.
    int nv = pptbf_u32(arity + 0.5);
    float p2 = 1.0;
    if (nv < 0 || nv > 200)
        nv = 200;
    for (int k = 0; k < nv; k++)
        p2 = p2 * 2.0;
    float Delta = PPTBF_TWO_PI_F / p2;
    float beta = Delta * rho0;
    float ap = aq - beta;
    if (ap < 0.0)
        ap = ap + PPTBF_TWO_PI_F;
    int j = int(ap / Delta);
    float Dj = Delta * float(j);

    // Three boundary walks: theta0, theta1 and (l_c != 0) theta2 or theta_-1, the choice
    // depending on alpha_M computed from the first two (single celldist call site).
    float rh[3], cw[3], sw[3];
    float Sx = 0.0, Sy = 0.0, Ex = 0.0, Ey = 0.0, Mx = 0.0, My = 0.0;
    int towards_E = 0;
    int nwalk = (lc == 0.0) ? 2 : 3;   // l_c = 0: (1 - 0)*(1 - rE/lam_p) + 0*(...): d_s unused
    for (int w = 0; w < nwalk; w++) {
        float th;
        if (w == 0) {
            th = Dj + beta;
        } else if (w == 1) {
            th = (Dj + Delta) + beta;
        } else {
            Mx = (Sx + Ex) / 2.0;
            My = (Sy + Ey) / 2.0;
            float mux = Mx - ox, muy = My - oy;
            float ml = sqrt(mux * mux + muy * muy);
            mux = mux / ml;
            muy = muy / ml;
            float aM = pptbf_acos(pptbf_clamp11(mux));
            if (muy < 0.0)
                aM = PPTBF_TWO_PI_F - aM;
            float da = fabs(aq - aM);
            float D2 = 2.0 * Delta;
            if (da > D2 && aq < D2)
                aM = aM - PPTBF_TWO_PI_F;
            else if (da > D2 && aq > PPTBF_TWO_PI_F - D2)
                aM = aM + PPTBF_TWO_PI_F;
            towards_E = (aq > aM);
            th = towards_E ? (Dj + 2.0 * Delta) + beta : (Dj - Delta) + beta;
        }
        float ct, st;
        sincos(th, st, ct);   // built-in (see pptbf_math.h)
        cw[w] = ct;
        sw[w] = st;
        rh[w] = pptbf_celldist(ct, st, ox, oy, ocx, ocy, ohx, ohy, s0, cpx, cpy, ccx, ccy, chx,
                               chy, cid, cdist, ncand, lam, prune, c2, fast, Tcap, Sb, ulpC, sg0,
                               sg1, sgl, sgr, sgb, sgt, tra0, tra1, trb0, trb1, L0, cgx, cgy,
                               cnm, cdn, clk);
        if (w == 0) {
            Sx = ox + rh[0] * ct;
            Sy = oy + rh[0] * st;
        } else if (w == 1) {
            Ex = ox + rh[1] * ct;
            Ey = oy + rh[1] * st;
        }
    }
    // lambda_p with O - A = -(rho(theta0) cos theta0, rho(theta0) sin theta0) (§5.4.3).
    float lam_p = pptbf_ray(-(rh[0] * cw[0]), -(rh[0] * sw[0]), ux, uy, Sx, Sy, Ex, Ey);
    int undef = (lc < 1.0) && pptbf_ray_undefined(-(rh[0] * cw[0]), -(rh[0] * sw[0]), ux, uy,
                                                  Sx, Sy, Ex, Ey);
    float cv;
    if (lc == 0.0) {
        cv = 1.0 - rE / lam_p;
    } else {
        float Nx = ox + rh[2] * cw[2], Ny = oy + rh[2] * sw[2];
        float Bsx, Bsy, Cx, Cy;
        if (towards_E) {
            float Npx = (Nx + Ex) / 2.0, Npy = (Ny + Ey) / 2.0;
            float ls = pptbf_ray(ox - Mx, oy - My, ux, uy, Mx, My, Npx, Npy);
            undef = undef || pptbf_ray_undefined(ox - Mx, oy - My, ux, uy, Mx, My, Npx, Npy);
            Bsx = ux * ls + ox;
            Bsy = uy * ls + oy;
            float t = pptbf_len(Bsx - Mx, Bsy - My) / pptbf_len(Npx - Mx, Npy - My);
            float t1 = 1.0 - t;
            float Q0x = t * Ex + t1 * Mx, Q0y = t * Ey + t1 * My;
            float Q1x = t * Npx + t1 * Ex, Q1y = t * Npy + t1 * Ey;
            Cx = t * Q1x + t1 * Q0x;
            Cy = t * Q1y + t1 * Q0y;
        } else {
            float Npx = (Nx + Sx) / 2.0, Npy = (Ny + Sy) / 2.0;
            float ls = pptbf_ray(ox - Npx, oy - Npy, ux, uy, Npx, Npy, Mx, My);
            undef = undef || pptbf_ray_undefined(ox - Npx, oy - Npy, ux, uy, Npx, Npy, Mx, My);
            Bsx = ux * ls + ox;
            Bsy = uy * ls + oy;
            float t = pptbf_len(Bsx - Npx, Bsy - Npy) / pptbf_len(Mx - Npx, My - Npy);
            float t1 = 1.0 - t;
            float Q0x = t * Sx + t1 * Npx, Q0y = t * Sy + t1 * Npy;
            float Q1x = t * Mx + t1 * Sx, Q1y = t * My + t1 * Sy;
            Cx = t * Q1x + t1 * Q0x;
            Cy = t * Q1y + t1 * Q0y;
        }
        float dS = pptbf_len(Bsx - ox, Bsy - oy);
        float dB = pptbf_len(Cx - ox, Cy - oy);
        if (lc < 1.0)
            cv = (1.0 - lc) * (1.0 - rE / lam_p) + lc * (1.0 - rE / dS);
        else if (lc < 2.0)
            cv = (2.0 - lc) * (1.0 - rE / dS) + (lc - 1.0) * (1.0 - rE / dB);
        else
            cv = 1.0 - rE / dB;
    }
    if (undef)
        return -1.0;   // undefined: the caller makes the pixel 0
    if (cv < 0.0)
        cv = 0.0;
    else if (cv > 1.0)
        cv = 1.0;
    return cv;
}

#endif  // PPTBF_WINDOW_H
