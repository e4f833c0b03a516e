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

// nearest(z) == s0 (§5.4.2: argmin over all nc points of D_c(z, .; norm 2, lam), lowest index
// on ties), with an early exit as soon as another point wins. cand[0..ncand-1] = the other
// points sorted by cdist = |p_k - p_s0| (-1: no lower bound for this point, always tested).
// Pruning (prune != 0, 0 <= lam <= 1): for a point strictly inside its own cell rectangle
// the border distances in e_x, e_y are in (0, 2h], so e >= |z - p_k|_inf / (2 h_max) >=
// |z - p_k| / (2 sqrt 2 H) and D_c(z, p_k) >= c2 |z - p_k| >= c2 (cdist_k - |z - p_s0|)
// with c2 = (1 - lam) + lam / (2 sqrt 2 H) (H: largest half-size of the candidates; the
// triangle inequality). Once cdist_k > d0 / c2 + |z - p_s0| (plus a relative margin of
// 1e-5, far above float32 rounding) neither this nor any later candidate can win.
int pptbf_is_nearest(float zx, float zy, int s0, int cand[36], float cdist[36], int ncand,
                     float px[36], float py[36], float qcx[36], float qcy[36],
                     float qhx[36], float qhy[36], float lam, int prune, float c2)
{
    float d0 = 0.0;
    float lim = 0.0;
    for (int r = -1; r < ncand; r++) {
        int k = (r < 0) ? s0 : cand[r];
        if (r >= 0 && prune && cdist[r] > lim)
            return 1;
        float dk = pptbf_dc(zx, zy, px[k], py[k], qcx[k], qcy[k], qhx[k], qhy[k], 2.0, lam);
        if (r < 0) {
            d0 = dk;
            if (prune) {
                float rx = zx - px[s0], ry = zy - py[s0];
                float rz = sqrt(rx * rx + ry * ry);
                lim = ((d0 / c2 + rz) * 1.00001 + 1e-6) * 1.00001;
            }
        } else if (dk < d0 || (dk == d0 && k < s0)) {
            return 0;
        }
    }
    return 1;
}

// rho(theta) (§5.4.2): distance from the point s0 to the border of its cell along
// (ct, st) = (cos theta, sin theta), by a walk and a bisection. Written as one loop with a
// single nearest() call (OSL inlines every call site).
float pptbf_celldist(float ct, float st, int s0, int cand[36], float cdist[36], int ncand,
                     float px[36], float py[36], float qcx[36], float qcy[36],
                     float qhx[36], float qhy[36], float lam, int prune, float c2)
{
    float ox = px[s0], oy = py[s0];
    float z0x = ox + 0.1 * ct, z0y = oy + 0.1 * st;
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
        int inside = pptbf_is_nearest(tx, ty, s0, cand, cdist, ncand, px, py, qcx, qcy, qhx, qhy,
                                      lam, prune, c2);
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

float pptbf_len(float x, float y)
{
    return sqrt(x * x + y * y);
}

// §5.4 cellular window value cv0 of the nearest point s0 for the evaluation point q.
float pptbf_cellular(float qx, float qy, int s0, float rho0, float arity, float lc, float lam,
                     int ord[36], int nc, float px[36], float py[36], float qcx[36],
                     float qcy[36], float qhx[36], float qhy[36])
{
    float ox = px[s0], oy = py[s0];
    // Candidates of the nearest-point tests, sorted by distance to p_s0 (for the pruning of
    // pptbf_is_nearest; the order of the tests does not change their result).
    int cand[36];
    float cdist[36];
    int ncand = 0;
    float H = 0.0;
    for (int r = 1; r < nc; r++) {
        int k = ord[r];
        float ex = px[k] - ox, ey = py[k] - oy;
        float dk = sqrt(ex * ex + ey * ey);
        if (lam != 0.0) {
            if ((px[k] - qcx[k]) + qhx[k] > 0.0 && (qcx[k] + qhx[k]) - px[k] > 0.0
                && (py[k] - qcy[k]) + qhy[k] > 0.0 && (qcy[k] + qhy[k]) - py[k] > 0.0) {
                float hm = (qhx[k] > qhy[k]) ? qhx[k] : qhy[k];
                if (hm > H)
                    H = hm;
            } else {
                dk = -1.0;     // not strictly inside its own cell: no bound, always tested
            }
        }
        int pos = ncand;
        while (pos > 0 && cdist[pos - 1] > dk) {
            cand[pos] = cand[pos - 1];
            cdist[pos] = cdist[pos - 1];
            pos -= 1;
        }
        cand[pos] = k;
        cdist[pos] = dk;
        ncand += 1;
    }
    // (the bound costs a sqrt per test: only worth it for the larger point sets)
    int prune = (nc > 12) && ((lam == 0.0) || (lam > 0.0 && lam <= 1.0 && H > 0.0));
    float c2 = 1.0;
    if (lam != 0.0 && prune)
        c2 = (1.0 - lam) + lam / (2.82842712 * H);
    float dx = qx - ox, dy = qy - oy;
    float rE = sqrt(dx * dx + dy * dy);
    if (rE < 0.0001)
        return 1.0;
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
        rh[w] = pptbf_celldist(ct, st, s0, cand, cdist, ncand, px, py, qcx, qcy, qhx, qhy, lam,
                               prune, c2);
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
    float cv;
    if (lc == 0.0) {
        cv = 1.0 - rE / lam_p;
    } else {
        float Nx = ox + rh[2] * cw[2], Ny = oy + rh[2] * sw[2];
        float Bsx, Bsy, Cx, Cy;
        if (towards_E) {
            float Npx = (Nx + Ex) / 2.0, Npy = (Ny + Ey) / 2.0;
            float ls = pptbf_ray(ox - Mx, oy - My, ux, uy, Mx, My, Npx, Npy);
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
    if (cv < 0.0)
        cv = 0.0;
    else if (cv > 1.0)
        cv = 1.0;
    return cv;
}

#endif  // PPTBF_WINDOW_H
