// SPDX-License-Identifier: GPL-3.0-or-later
// PPTBF for Cycles OSL: per-cell outputs of the cell sigma0 that Random comes from (issue 12;
// the one definition is core.evaluator's cells=True, docs/osl.md "Per-cell outputs"):
// CellID, CellPosition, CellUV, EdgeDistance. Everything here only feeds those outputs, so
// Cycles' OSL optimiser drops it when they are unconnected (PPTBF and Random are untouched).

#ifndef PPTBF_CELLS_H
#define PPTBF_CELLS_H

#include "pptbf_pointprocess.h"

// D_c(q, p; c, h, pn, lam) from its Lp part lp (the expressions of pptbf_dc_lp: the same
// bits) and its gradient w.r.t. q, at dx = q_x - p_x, dy = q_y - p_y. Lp part:
// sgn(d)(|d|/lp)^(pn - 1) (0 where lp = 0 or d = 0; the built-in pow: Edge Distance only
// needs 1e-4, and the shader stays small); max part: the derivative of the larger e
// (e_x on ties).
float pptbf_dc_grad(float dx, float dy, float x2, float y2, float cx, float cy, float hx,
                    float hy, float pn, float lam, float lp, output float gx, output float gy)
{
    gx = 0.0;
    gy = 0.0;
    if (lp > 0.0) {
        float ax = fabs(dx) / lp, ay = fabs(dy) / lp;
        if (pn != 2.0) {
            float e = pn - 1.0;
            ax = (ax > 0.0) ? pow(ax, e) : 0.0;
            ay = (ay > 0.0) ? pow(ay, e) : 0.0;
        }
        gx = (dx > 0.0) ? ax : ((dx < 0.0) ? -ax : 0.0);
        gy = (dy > 0.0) ? ay : ((dy < 0.0) ? -ay : 0.0);
    }
    if (lam == 0.0)
        return lp;             // (1 - 0) lp + 0 max(e); (1 - 0) g + 0 dM = g
    float wx = (dx < 0.0) ? (x2 - cx) + hx : (cx + hx) - x2;
    float wy = (dy < 0.0) ? (y2 - cy) + hy : (cy + hy) - y2;
    float ex = fabs(dx) / wx;
    float ey = fabs(dy) / wy;
    float mx = 0.0, my = 0.0;
    if (ex >= ey)
        mx = (dx < 0.0) ? -1.0 / wx : 1.0 / wx;
    else
        my = (dy < 0.0) ? -1.0 / wy : 1.0 / wy;
    gx = (1.0 - lam) * gx + lam * mx;
    gy = (1.0 - lam) * gy + lam * my;
    float m = (ex > ey) ? ex : ey;
    return (1.0 - lam) * lp + lam * m;
}

// The four outputs for sigma0 = point k0 of the nc points. lpk: the Lp parts of the
// ordering's D_c values; (zx, zy): sigma0's seed position (the canonical copy in periodic
// mode); ca, sa = cos, sin of -alpha; sxa the aspect ratio.
void pptbf_cell_outputs(int k0, int nc, float qx, float qy, float px[36], float py[36],
                        float qcx[36], float qcy[36], float qhx[36], float qhy[36],
                        float lpk[36], float zx, float zy, float pn, float lam, float ca,
                        float sa, float sxa, float zoom, float shx, float shy, output float id,
                        output point pos, output point cuv, output float edge)
{
    // Cell ID: the two U() arguments of sigma0's window seeding, 12 bits of each.
    int Ux = pptbf_u32(zx * 12.0 + 7.0), Uy = pptbf_u32(zy * 12.0 + 1.0);
    id = float((Ux & 4095) + 4096 * (Uy & 4095));
    // Cell Position: §3.3 inverted (turbulence not inverted).
    float xr = ((zx - 100.0) / zoom) * sxa;
    float yr = (zy - 100.0) / zoom;
    float X = xr * ca - yr * sa;
    float Y = xr * sa + yr * ca;
    pos = point(X - shx, Y - shy, 0.0);
    // Cell UV: q - p0 over the longer side of sigma0's rectangle.
    float L = 2.0 * ((qhx[k0] > qhy[k0]) ? qhx[k0] : qhy[k0]);
    cuv = point(0.5 + (qx - px[k0]) / L, 0.5 + (qy - py[k0]) / L, 0.0);
    // Edge Distance: first-order distance to the bisectors D_k = D_0 of the squared
    // distances; it = -1 is sigma0 itself (one call site: OSL inlines each).
    float d00 = 0.0, a0x = 0.0, a0y = 0.0;
    float tmin = 0.0;
    int found = 0;
    for (int it = -1; it < PPTBF_MAXPTS; it++) {
        if (it >= nc)
            break;
        if (it == k0)
            continue;
        int k = PPTBF_IX((it < 0) ? k0 : it, 36);
        float gkx, gky;
        float dk = pptbf_dc_grad(qx - px[k], qy - py[k], px[k], py[k], qcx[k], qcy[k], qhx[k],
                                 qhy[k], pn, lam, lpk[k], gkx, gky);
        if (it < 0) {
            d00 = dk * dk;
            a0x = dk * gkx;
            a0y = dk * gky;
            continue;
        }
        float gx = 2.0 * (dk * gkx - a0x), gy = 2.0 * (dk * gky - a0y);
        float n = sqrt(gx * gx + gy * gy);
        if (!(n > 0.0))
            continue;
        float t = (dk * dk - d00) / n;
        if (!found || t < tmin) {
            tmin = t;
            found = 1;
        }
    }
    edge = (found && tmin > 0.0 && isfinite(tmin)) ? tmin / L : 0.0;
}

#endif  // PPTBF_CELLS_H
