// SPDX-License-Identifier: GPL-3.0-or-later
// PPTBF for Cycles OSL: point process (spec §4): pavements, point sets, relaxation,
// cell-aware distance, neighbour ordering.
//
// A pavement is 9 cells (centre cx, cy, half-size hx, hy). A point list holds at most 36
// points: position (px, py) plus the centre and half-size of the (sub-)cell it belongs to.

#ifndef PPTBF_POINTPROCESS_H
#define PPTBF_POINTPROCESS_H

#include "pptbf_rng.h"

#define PPTBF_MAXPTS 36

// Tiling code -> base tiling and its constants (§4.1).
#define PPTBF_PAVE 0
#define PPTBF_PAVED 1
#define PPTBF_PAVEB 2
#define PPTBF_PAVEC 3

void pptbf_tiling_info(int tt, output int base, output float psi, output int D, output int NX,
                       output int nrelax, output float rx, output float ry)
{
    base = PPTBF_PAVE; psi = 0.0; D = 1; NX = 0; nrelax = 0; rx = 0.0; ry = 0.0;
    if (tt == 1) { psi = 0.5; }
    else if (tt == 2) { psi = 1.0; nrelax = 5; }
    else if (tt == 3) { psi = 0.5; nrelax = 5; }
    else if (tt == 4) { D = 2; }
    else if (tt == 5) { D = 3; }
    else if (tt == 6) { rx = 0.8; ry = 0.8; }
    else if (tt == 7) { psi = 0.5; rx = 0.8; ry = 0.8; }
    else if (tt == 8) { rx = 0.8; }
    else if (tt == 9) { psi = 0.5; rx = 0.8; }
    else if (tt >= 10 && tt <= 13) {
        base = PPTBF_PAVED; D = 0; NX = (tt <= 11) ? 2 : 3;
        psi = (tt == 11 || tt == 13) ? 0.5 : 0.0;
    }
    else if (tt == 14 || tt == 15) { base = PPTBF_PAVEB; D = 0; NX = 1; psi = (tt == 15) ? 0.5 : 0.0; }
    else if (tt == 16 || tt == 17) { base = PPTBF_PAVEC; D = 0; NX = 1; psi = (tt == 17) ? 0.5 : 0.0; }
}

// First draw after seeding(a, b, 0).
float pptbf_nu(int perm[1024], int a, int b)
{
    int sh, sl;
    pptbf_seed(perm, a, b, sh, sl);
    return pptbf_next(sh, sl);
}

// Periodic mode (docs/osl.md, "Periodic mode"; addon/core/periodic.py): o + ((n - o) mod p),
// the canonical copy of lattice index n.
int pptbf_wrap(int n, int p, int o)
{
    int m = (n - o) % p;
    if (m < 0)
        m += p;
    return o + m;
}

// Cell coordinate fa + num / den of a deterministic tiling (num a small half-integer
// multiple of 1/den units). Periodic (P > 0): re-expressed relative to the cell's home unit
// square a + floor(num / den), which is wrapped; sh = the integer shift (home - wrapped).
float pptbf_cellc(float fa, float num, float den, int a, int P, int O, output float sh)
{
    sh = 0.0;
    if (P > 0) {
        int k = int(floor(num / den));
        int h = a + k;
        int w = pptbf_wrap(h, P, O);
        sh = float(h - w);
        return float(w) + (num - float(k) * den) / den;
    }
    return fa + num / den;
}

// §4.2.1 pave (REGULAR, IRREGULAR, IRREGULARX). The border offsets are shared between
// neighbours: e_T of row j is e_B of row j + 1 and e_R of column i is e_L of column i + 1
// (same seeding arguments: X_c + 1 and Y_r + 1 are exact small integers), so 4 + 3*4 nu()
// instead of 4*9; with r = 0 the offsets are (+-)0 and no draw is made (each nu() has its
// own seeding, so skipping one has no side effect).
// Periodic (Px > 0): the seeds, row offsets and cells use the wrapped column/row, (tx, ty)
// = unwrapped - wrapped.
void pptbf_pave(int perm[1024], float x, float y, int D, float rx, float ry,
                int Px, int Py, int Ox, int Oy,
                output float cx[9], output float cy[9], output float hx[9], output float hy[9],
                output float tx[9], output float ty[9])
{
    int a = int(floor(x));
    int b = int(floor(y));
    float eb[4];
    for (int j = -1; j <= 2; j++) {
        float Yr = float(b) + float(j);
        if (Px > 0)
            Yr = float(pptbf_wrap(b + j, Py, Oy));
        eb[j + 1] = 0.0;
        if (ry != 0.0)
            eb[j + 1] = (pptbf_nu(perm, 3, pptbf_u32(Yr + 10.0)) * ry) * 0.5;
    }
    for (int j = -1; j <= 1; j++) {
        float Yr = float(b) + float(j);
        float Yu = Yr;
        float o;
        if (Px > 0) {
            Yr = float(pptbf_wrap(b + j, Py, Oy));
            o = float(pptbf_wrap(int(Yr), D, 0)) / float(D);
        } else {
            o = float(pptbf_urem(int(Yr), D)) / float(D);
        }
        int sy0 = pptbf_u32(Yr + 10.0);
        float eB = eb[j + 1], eT = eb[j + 2];
        float hy_ = 0.5 * ((eT + 1.0) - eB);
        float cy_ = (Yr + eB) + hy_;
        float el[4];
        for (int i = -1; i <= 2; i++) {
            float Xc = float(a) + float(i);
            if (Px > 0)
                Xc = float(pptbf_wrap(a + i, Px, Ox));
            el[i + 1] = 0.0;
            if (rx != 0.0)
                el[i + 1] = (pptbf_nu(perm, pptbf_u32(Xc + 5.0), sy0) * rx) * 0.5;
        }
        for (int i = -1; i <= 1; i++) {
            float Xc = float(a) + float(i);
            int n = 3 * (j + 1) + (i + 1);
            if (Px > 0) {
                float Xw = float(pptbf_wrap(a + i, Px, Ox));
                tx[n] = Xc - Xw;
                ty[n] = Yu - Yr;
                Xc = Xw;
            }
            float eL = el[i + 1], eR = el[i + 2];
            hx[n] = 0.5 * ((eR + 1.0) - eL);
            hy[n] = hy_;
            cx[n] = ((Xc + o) + eL) + hx[n];
            cy[n] = cy_;
        }
    }
}

// The non-periodic pave (tests/osl/pptbf_rng_test.osl calls it so).
void pptbf_pave(int perm[1024], float x, float y, int D, float rx, float ry,
                output float cx[9], output float cy[9], output float hx[9], output float hy[9])
{
    float tx[9], ty[9];
    pptbf_pave(perm, x, y, D, rx, ry, 0, 0, 0, 0, cx, cy, hx, hy, tx, ty);
}

// §4.2.2 paved (CROSS), N (here NX) in {2, 3}.
void pptbf_paved(float x, float y, int NX, int Px, int Py, int Ox, int Oy,
                 output float cx[9], output float cy[9], output float hx[9], output float hy[9],
                 output float tx[9], output float ty[9])
{
    int a = int(floor(x));
    int b = int(floor(y));
    float fa = float(a), fb = float(b);
    float fx = x - fa, fy = y - fb;
    int M = 2 * NX;
    float fM = float(M);
    int qx = int(fx * fM);
    int qy = int(fy * fM);
    float NX2 = float(NX) * 0.5;
    float hl = NX2 / fM;      // long half-size
    float hs = 0.5 / fM;     // short half-size
    float sh_;
    int horiz = (qy <= qx && qx <= qy + NX - 1) || (qy - M <= qx && qx <= qy + NX - 1 - M);
    if (horiz) {
        int ryy = qy;
        int rxx = (qy <= qx && qx <= qy + NX - 1) ? qy : qy - M;
        float Rx = float(rxx), Ry = float(ryy);
        for (int i = 0; i < 3; i++) {
            float t = float(i - 1);
            cx[3 * i] = pptbf_cellc(fa, ((Rx + t) + NX2), fM, a, Px, Ox, sh_); tx[3 * i] = sh_;
            cy[3 * i] = pptbf_cellc(fb, ((Ry + t) + 0.5), fM, b, Py, Oy, sh_); ty[3 * i] = sh_;
            hx[3 * i] = hl; hy[3 * i] = hs;
            cx[3 * i + 1] = pptbf_cellc(fa, ((Rx + float(i - 2)) + 0.5), fM, a, Px, Ox, sh_); tx[3 * i + 1] = sh_;
            cy[3 * i + 1] = pptbf_cellc(fb, ((Ry + t) + NX2), fM, b, Py, Oy, sh_); ty[3 * i + 1] = sh_;
            hx[3 * i + 1] = hs; hy[3 * i + 1] = hl;
            cx[3 * i + 2] = pptbf_cellc(fa, (((Rx + t) + float(NX)) + 0.5), fM, a, Px, Ox, sh_); tx[3 * i + 2] = sh_;
            cy[3 * i + 2] = pptbf_cellc(fb, ((Ry + float(i)) - NX2), fM, b, Py, Oy, sh_); ty[3 * i + 2] = sh_;
            hx[3 * i + 2] = hs; hy[3 * i + 2] = hl;
        }
    } else {
        int rxx = qx;
        int ryy = (qx + 1 <= qy && qy <= qx + NX) ? qx + 1 : qx + 1 - M;
        float Rx = float(rxx), Ry = float(ryy);
        for (int i = 0; i < 3; i++) {
            float t = float(i - 1);
            cx[3 * i] = pptbf_cellc(fa, ((Rx + t) + 0.5), fM, a, Px, Ox, sh_); tx[3 * i] = sh_;
            cy[3 * i] = pptbf_cellc(fb, ((Ry + t) + NX2), fM, b, Py, Oy, sh_); ty[3 * i] = sh_;
            hx[3 * i] = hs; hy[3 * i] = hl;
            cx[3 * i + 1] = pptbf_cellc(fa, ((Rx + t) + NX2), fM, a, Px, Ox, sh_); tx[3 * i + 1] = sh_;
            cy[3 * i + 1] = pptbf_cellc(fb, ((Ry + float(i - 2)) + 0.5), fM, b, Py, Oy, sh_); ty[3 * i + 1] = sh_;
            hx[3 * i + 1] = hl; hy[3 * i + 1] = hs;
            cx[3 * i + 2] = pptbf_cellc(fa, ((Rx + t) - NX2), fM, a, Px, Ox, sh_); tx[3 * i + 2] = sh_;
            cy[3 * i + 2] = pptbf_cellc(fb, (((Ry + t) + float(NX - 1)) + 0.5), fM, b, Py, Oy, sh_); ty[3 * i + 2] = sh_;
            hx[3 * i + 2] = hl; hy[3 * i + 2] = hs;
        }
    }
}

// One cell of paveb: anchor (mx, my) in fifths, half-size d (the cells are placed by one
// loop below, so that the periodic form is inlined once).
void pptbf_paveb_cell(int mx, int my, float d, int n,
                      output int ax[9], output int ay[9], output float hx[9], output float hy[9])
{
    ax[n] = mx;
    ay[n] = my;
    hx[n] = d;
    hy[n] = d;
}

// §4.2.3 paveb (BISQUARE).
void pptbf_paveb(float x, float y, int Px, int Py, int Ox, int Oy,
                 output float cx[9], output float cy[9], output float hx[9], output float hy[9],
                 output float tx[9], output float ty[9])
{
    int a = int(floor(x));
    int b = int(floor(y));
    float fa = float(a), fb = float(b);
    int qx = int((x - fa) * 5.0);
    int qy = int((y - fb) * 5.0);
    float dbig = 0.2, dsmall = 0.1;
    int ax[9], ay[9];
    int found = 0;
    for (int i = 0; i < 3 && !found; i++) {
        for (int j = 0; j < 3 && !found; j++) {
            int bx = -2 + 2 * i + j;
            int by = 1 - i + 2 * j;
            if (bx <= qx && qx <= bx + 1 && by <= qy && qy <= by + 1) {
                found = 1;
                pptbf_paveb_cell(bx - 3 + 0 + 1, by - 1 + 2 - 0, dbig, 0, ax, ay, hx, hy); // (0,1)
                pptbf_paveb_cell(bx - 3 + 2 + 0, by - 1 + 0 - 1, dbig, 1, ax, ay, hx, hy); // (1,0)
                pptbf_paveb_cell(bx - 3 + 2 + 1, by - 1 + 2 - 1, dbig, 2, ax, ay, hx, hy); // (1,1)
                pptbf_paveb_cell(bx - 3 + 2 + 2, by - 1 + 4 - 1, dbig, 3, ax, ay, hx, hy); // (1,2)
                pptbf_paveb_cell(bx - 3 + 4 + 1, by - 1 + 2 - 2, dbig, 4, ax, ay, hx, hy); // (2,1)
                pptbf_paveb_cell(bx - 1, by, dsmall, 5, ax, ay, hx, hy);
                pptbf_paveb_cell(bx, by + 2, dsmall, 6, ax, ay, hx, hy);
                pptbf_paveb_cell(bx + 2, by + 1, dsmall, 7, ax, ay, hx, hy);
                pptbf_paveb_cell(bx + 1, by - 1, dsmall, 8, ax, ay, hx, hy);
            }
        }
    }
    for (int i = 0; i < 3 && !found; i++) {
        for (int j = 0; j < 2 && !found; j++) {
            if (qx == 2 * i + j && qy == 2 + 2 * j - i) {
                found = 1;
                pptbf_paveb_cell(qx, qy, dsmall, 0, ax, ay, hx, hy);
                pptbf_paveb_cell(qx - 2, qy + 1, dsmall, 1, ax, ay, hx, hy);
                pptbf_paveb_cell(qx + 1, qy + 2, dsmall, 2, ax, ay, hx, hy);
                pptbf_paveb_cell(qx - 1, qy - 2, dsmall, 3, ax, ay, hx, hy);
                pptbf_paveb_cell(qx + 2, qy - 1, dsmall, 4, ax, ay, hx, hy);
                pptbf_paveb_cell(qx - 2, qy - 1, dbig, 5, ax, ay, hx, hy);
                pptbf_paveb_cell(qx - 1, qy + 1, dbig, 6, ax, ay, hx, hy);
                pptbf_paveb_cell(qx + 1, qy, dbig, 7, ax, ay, hx, hy);
                pptbf_paveb_cell(qx, qy - 2, dbig, 8, ax, ay, hx, hy);
            }
        }
    }
    for (int n = 0; n < 9; n++) {
        float sx_, sy_;
        cx[n] = pptbf_cellc(fa, float(ax[n]), 5.0, a, Px, Ox, sx_) + hx[n];
        cy[n] = pptbf_cellc(fb, float(ay[n]), 5.0, b, Py, Oy, sy_) + hy[n];
        tx[n] = sx_;
        ty[n] = sy_;
    }
}

// §4.2.4 pavec (APAVEMENT). Tables indexed [qq*9 + n].
void pptbf_pavec(float x, float y, int Px, int Py, int Ox, int Oy,
                 output float cx[9], output float cy[9], output float hx[9], output float hy[9],
                 output float tx[9], output float ty[9])
{
    float SX[81] = {
        1.0, 1.5, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 1.0,
        1.5, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5, 1.0, 1.0,
        0.5, 1.5, 1.0, 1.0, 0.5, 0.5, 1.5, 1.0, 1.0,
        1.0, 1.0, 1.5, 0.5, 1.5, 1.0, 0.5, 0.5, 0.5,
        0.5, 1.0, 1.0, 0.5, 0.5, 1.0, 1.5, 1.5, 1.5,
        0.5, 1.0, 0.5, 0.5, 1.5, 1.0, 1.0, 1.5, 1.0,
        1.0, 0.5, 1.0, 0.5, 0.5, 1.5, 1.0, 1.0, 1.0,
        0.5, 1.0, 1.0, 1.0, 1.5, 0.5, 0.5, 0.5, 1.0,
        1.0, 1.0, 1.5, 0.5, 1.5, 1.0, 0.5, 0.5, 0.5 };
    float SY[81] = {
        1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5,
        0.5, 1.0, 1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5,
        1.0, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5, 0.5, 1.0,
        0.5, 1.0, 0.5, 1.0, 0.5, 1.0, 1.0, 0.5, 1.0,
        0.5, 1.0, 0.5, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5,
        1.0, 1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 0.5,
        0.5, 1.0, 1.0, 0.5, 1.0, 0.5, 0.5, 0.5, 0.5,
        1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5,
        0.5, 1.0, 0.5, 1.0, 0.5, 1.0, 1.0, 0.5, 1.0 };
    float OX[81] = {
        1, 0, 3, 3, 3, 3, 1, 0, -1,
        0, -1, 0, 1, 3, 3, 3, 1, -1,
        3, 0, 1, 1, 3, 4, 4, 3, 1,
        3, 1, 0, 3, 4, 5, 4, 3, 4,
        3, 1, 3, 4, 3, 1, 0, 4, 0,
        3, 1, 3, 4, 4, 3, 1, 0, 1,
        1, 0, 1, 3, 3, 0, -1, 3, 3,
        0, -1, 1, 1, 0, -1, -1, -1, -1,
        -1, -3, -4, -1, 0, 1, 0, -1, -1 };
    float OY[81] = {
        1, 3, 3, 2, 1, -1, 0, 0, 2,
        3, 3, 4, 4, 3, 2, 1, 1, 2,
        3, 3, 4, 5, 5, 4, 3, 2, 1,
        2, 1, 3, 3, 3, 1, 0, 1, 4,
        1, 1, 2, 1, -1, 0, 3, 3, -1,
        -1, 1, 1, 0, -1, -2, -3, -1, 0,
        0, 0, 1, 1, -1, -1, -2, -2, 2,
        0, 2, 1, 0, -1, -1, 1, 3, -2,
        2, 1, 3, 3, 3, 1, 0, 1, -1 };
    int a = int(floor(x));
    int b = int(floor(y));
    float fa = float(a), fb = float(b);
    int qx = int((x - fa) * 4.0);
    int qy = int((y - fb) * 4.0);
    int qq = 0;
    if (qx >= 1 && qx <= 2 && qy >= 1 && qy <= 2) qq = 0;
    else if (qx >= 0 && qx <= 2 && qy == 3) qq = 1;
    else if (qx == 3 && qy == 3) qq = 2;
    else if (qx == 3 && qy == 2) qq = 3;
    else if (qx == 3 && qy == 1) qq = 4;
    else if (qx == 3 && qy == 0) qq = 5;
    else if (qx >= 1 && qx <= 2 && qy == 0) qq = 6;
    else if (qx == 0 && qy >= 0 && qy <= 1) qq = 7;
    else if (qx == 0 && qy == 2) qq = 8;
    for (int n = 0; n < 9; n++) {
        int k = qq * 9 + n;
        float sx = SX[k] / 4.0, sy = SY[k] / 4.0;
        hx[n] = sx;
        hy[n] = sy;
        float sx_, sy_;
        cx[n] = pptbf_cellc(fa, OX[k], 4.0, a, Px, Ox, sx_) + sx;
        cy[n] = pptbf_cellc(fb, OY[k], 4.0, b, Py, Oy, sy_) + sy;
        tx[n] = sx_;
        ty[n] = sy_;
    }
}

// Periodic (Px > 0): the canonical copies of the cells and their integer shifts (tx, ty)
// (the cell seen from q is the canonical one translated by them); else tx, ty are not set.
void pptbf_pavement(int perm[1024], float x, float y, int base, int D, int NX, float rx, float ry,
                    int Px, int Py, int Ox, int Oy,
                    output float cx[9], output float cy[9], output float hx[9], output float hy[9],
                    output float tx[9], output float ty[9])
{
    if (base == PPTBF_PAVE)
        pptbf_pave(perm, x, y, D, rx, ry, Px, Py, Ox, Oy, cx, cy, hx, hy, tx, ty);
    else if (base == PPTBF_PAVED)
        pptbf_paved(x, y, NX, Px, Py, Ox, Oy, cx, cy, hx, hy, tx, ty);
    else if (base == PPTBF_PAVEB)
        pptbf_paveb(x, y, Px, Py, Ox, Oy, cx, cy, hx, hy, tx, ty);
    else
        pptbf_pavec(x, y, Px, Py, Ox, Oy, cx, cy, hx, hy, tx, ty);
}

// Emit one point of a sub-cell (centre scx, scy; half-size w, w2) (§4.3). draws = 0: the
// jitter draws (the last ones of the cell's stream) are skipped and the point is put at the
// centre; only used when the final jitter blend is 0 (p*0 + c*1 = c for any finite p).
void pptbf_emit(output int sh, output int sl, int draws, float scx, float scy, float w, float w2,
                output float px[36], output float py[36], output float qcx[36],
                output float qcy[36], output float qhx[36], output float qhy[36],
                output int n)
{
    float rx = 0.0, ry = 0.0;
    if (draws) {
        rx = (w * pptbf_next(sh, sl)) * 0.9;
        ry = (w2 * pptbf_next(sh, sl)) * 0.9;
    }
    if (n < PPTBF_MAXPTS) {
        int m = PPTBF_IX(n, PPTBF_MAXPTS);
        px[m] = scx + rx;
        py[m] = scy + ry;
        qcx[m] = scx;
        qcy[m] = scy;
        qhx[m] = w;
        qhy[m] = w2;
        n += 1;
    }
}

// §4.3 PP_pointset of one cell (centre chx, chy; half-size hhx, hhy) of the 9: its points
// are appended from index n.
void pptbf_pointset_cell(int perm[1024], float chx, float chy, float hhx, float hhy, float psi,
                         int draws,
                         output float px[36], output float py[36], output float qcx[36],
                         output float qcy[36], output float qhx[36], output float qhy[36],
                         output int n)
{
    {
        int sh = 0, sl = 0;
        float zeta = 1.0;      // psi = 0: zeta < psi is false for every zeta >= 0
        if (psi > 0.0 || draws) {
            pptbf_seed(perm, int(floor(15.0 * chx)) + 10, int(floor(10.0 * chy)) + 3, sh, sl);
            zeta = 0.5 * pptbf_next(sh, sl) + 0.5;
        }
        float dh = fabs(hhx - hhy);
        float Lx = chx - hhx;
        float By = chy - hhy;
        // (psi > 0 first: with psi = 0, zeta < psi is false and the sub-division code folds away)
        if (psi > 0.0 && dh < 0.1 && zeta < psi) {
            float Yx = 0.179999992 * pptbf_next(sh, sl);   // k = fl(0.2*0.9) (§4.3 note)
            float chix = 0.5 + Yx, omx = 0.5 - Yx;
            float Yy = 0.179999992 * pptbf_next(sh, sl);
            float chiy = 0.5 + Yy, omy = 0.5 - Yy;
            float w1x = ((chix * 2.0) * hhx) * 0.5;
            float w2x = ((omx * 2.0) * hhx) * 0.5;
            float w1y = ((chiy * 2.0) * hhy) * 0.5;
            float w2y = ((omy * 2.0) * hhy) * 0.5;
            float lcx = Lx + w1x;
            float rcx = (Lx + (chix * 2.0) * hhx) + w2x;
            float bcy = By + w1y;
            float tcy = (By + (chiy * 2.0) * hhy) + w2y;
            pptbf_emit(sh, sl, draws, lcx, bcy, w1x, w1y, px, py, qcx, qcy, qhx, qhy, n);
            pptbf_emit(sh, sl, draws, rcx, bcy, w2x, w1y, px, py, qcx, qcy, qhx, qhy, n);
            pptbf_emit(sh, sl, draws, lcx, tcy, w1x, w2y, px, py, qcx, qcy, qhx, qhy, n);
            pptbf_emit(sh, sl, draws, rcx, tcy, w2x, w2y, px, py, qcx, qcy, qhx, qhy, n);
        } else if (psi > 0.0 && hhx > hhy + 0.1 && zeta < psi) {
            float X = 0.2 * (0.5 * pptbf_next(sh, sl) + 0.5);
            float chix = 0.4 + X, omx = 0.6 - X;
            float w1x = ((chix * 2.0) * hhx) * 0.5;
            float w2x = ((omx * 2.0) * hhx) * 0.5;
            float wy = ((1.0 * 2.0) * hhy) * 0.5;
            float ccy = By + wy;
            pptbf_emit(sh, sl, draws, Lx + w1x, ccy, w1x, wy, px, py, qcx, qcy, qhx, qhy, n);
            pptbf_emit(sh, sl, draws, (Lx + (chix * 2.0) * hhx) + w2x, ccy, w2x, wy,
                       px, py, qcx, qcy, qhx, qhy, n);
        } else if (psi > 0.0 && hhy > hhx + 0.1 && zeta < psi) {
            float X = 0.2 * (0.5 * pptbf_next(sh, sl) + 0.5);
            float chiy = 0.4 + X, omy = 0.6 - X;
            float wx = ((1.0 * 2.0) * hhx) * 0.5;
            float w1y = ((chiy * 2.0) * hhy) * 0.5;
            float w2y = ((omy * 2.0) * hhy) * 0.5;
            float ccx = Lx + wx;
            pptbf_emit(sh, sl, draws, ccx, By + w1y, wx, w1y, px, py, qcx, qcy, qhx, qhy, n);
            pptbf_emit(sh, sl, draws, ccx, (By + (chiy * 2.0) * hhy) + w2y, wx, w2y,
                       px, py, qcx, qcy, qhx, qhy, n);
        } else {
            pptbf_emit(sh, sl, draws, chx, chy, hhx, hhy, px, py, qcx, qcy, qhx, qhy, n);
        }
    }
}

// §4.4 relaxation of the m points g around the base cell (bcx, bcy, bhx, bhy), 5 Jacobi
// iterations; the relaxed points inside the base cell are appended to the output list.
void pptbf_relax_append(float gx_in[36], float gy_in[36], float gcx[36], float gcy[36],
                        float ghx[36], float ghy[36], int m, int nrelax,
                        float bcx, float bcy, float bhx, float bhy,
                        output float px[36], output float py[36], output float qcx[36],
                        output float qcy[36], output float qhx[36], output float qhy[36],
                        output int n)
{
    float gx[36], gy[36], nx[36], ny[36];
    for (int k = 0; k < m; k++) { gx[k] = gx_in[k]; gy[k] = gy_in[k]; }
    float xlo = bcx - bhx, xhi = bcx + bhx, ylo = bcy - bhy, yhi = bcy + bhy;
    for (int it = 0; it < nrelax; it++) {
        for (int k = 0; k < m; k++) {
            nx[k] = gx[k];
            ny[k] = gy[k];
            if (xlo <= gx[k] && gx[k] <= xhi && ylo <= gy[k] && gy[k] <= yhi) {
                float d0 = 100000.0, d1 = 100000.0, d2 = 100000.0;
                int i0 = 0, i1 = 0, i2 = 0;
                for (int j = 0; j < m; j++) {
                    if (j == k)
                        continue;
                    float ddx = gx[j] - gx[k], ddy = gy[j] - gy[k];
                    float dd = sqrt(ddx * ddx + ddy * ddy);
                    if (dd < d0) { d2 = d1; i2 = i1; d1 = d0; i1 = i0; d0 = dd; i0 = j; }
                    else if (dd < d1) { d2 = d1; i2 = i1; d1 = dd; i1 = j; }
                    else if (dd < d2) { d2 = dd; i2 = j; }
                }
                float dirx = 0.0, diry = 0.0;
                for (int t = 0; t < 3; t++) {
                    int jj = (t == 0) ? i0 : ((t == 1) ? i1 : i2);
                    float vx = gx[jj] - gx[k], vy = gy[jj] - gy[k];
                    float nn = sqrt(vx * vx + vy * vy);
                    if (nn == 0.0)
                        nn = 1.0;
                    dirx = dirx + (vx / nn) / nn;
                    diry = diry + (vy / nn) / nn;
                }
                float l = sqrt(dirx * dirx + diry * diry);
                if (l == 0.0)
                    l = 1.0;
                float x = gx[k] - (dirx / l) * 0.05;
                float y = gy[k] - (diry / l) * 0.05;
                if (x < (gcx[k] - ghx[k]) + 0.05) x = (gcx[k] - ghx[k]) + 0.05;
                if (x > (gcx[k] + ghx[k]) - 0.05) x = (gcx[k] + ghx[k]) - 0.05;
                if (y < (gcy[k] - ghy[k]) + 0.05) y = (gcy[k] - ghy[k]) + 0.05;
                if (y > yhi) y = (gcy[k] + ghy[k]) - 0.05;   // base cell's top (kernel quirk)
                nx[k] = x;
                ny[k] = y;
            }
        }
        for (int k = 0; k < m; k++) { gx[k] = nx[k]; gy[k] = ny[k]; }
    }
    for (int k = 0; k < m; k++) {
        if (xlo <= gx[k] && gx[k] <= xhi && ylo <= gy[k] && gy[k] <= yhi && n < PPTBF_MAXPTS) {
            px[n] = gx[k]; py[n] = gy[k];
            qcx[n] = gcx[k]; qcy[n] = gcy[k]; qhx[n] = ghx[k]; qhy[n] = ghy[k];
            n += 1;
        }
    }
}

// Periodic mode: the points n0..n-1 belong to a cell of integer shift (tx, ty).
void pptbf_shift_range(int n0, int n, float tx, float ty, output float sx[36], output float sy[36])
{
    for (int i = n0; i < n; i++) {
        sx[PPTBF_IX(i, 36)] = tx;
        sy[PPTBF_IX(i, 36)] = ty;
    }
}

// §4.1-§4.5: the point list around q (before the jitter blend is applied by the caller).
// Periodic (Px > 0): the points of the canonical cells, and each point's integer shift
// (sx, sy) into the frame of q (addon/core/pointprocess.py, _build_periodic).
void pptbf_points(int perm[1024], int tt, float jitter, float qx, float qy,
                  int Px, int Py, int Ox, int Oy,
                  output float px[36], output float py[36], output float qcx[36],
                  output float qcy[36], output float qhx[36], output float qhy[36],
                  output float sx[36], output float sy[36], output int n)
{
    int base, D, NX, nrelax;
    float psi, rx, ry;
    pptbf_tiling_info(tt, base, psi, D, NX, nrelax, rx, ry);
    float cx[9], cy[9], hx[9], hy[9], tx[9], ty[9];
    pptbf_pavement(perm, qx, qy, base, D, NX, rx, ry, Px, Py, Ox, Oy, cx, cy, hx, hy, tx, ty);
    n = 0;
    if (nrelax == 0) {
        for (int k = 0; k < 9; k++) {
            int n0 = n;
            pptbf_pointset_cell(perm, cx[k], cy[k], hx[k], hy[k], psi, jitter != 0.0,
                                px, py, qcx, qcy, qhx, qhy, n);
            if (Px > 0)
                pptbf_shift_range(n0, n, tx[k], ty[k], sx, sy);
        }
    } else {
        for (int k = 0; k < 9; k++) {
            float ccx[9], ccy[9], chx[9], chy[9], ctx[9], cty[9];
            pptbf_pavement(perm, cx[k], cy[k], base, D, NX, rx, ry, Px, Py, Ox, Oy,
                           ccx, ccy, chx, chy, ctx, cty);
            float gx[36], gy[36], gcx[36], gcy[36], ghx[36], ghy[36];
            int m = 0;
            for (int kk = 0; kk < 9; kk++) {
                int m0 = m;
                pptbf_pointset_cell(perm, ccx[kk], ccy[kk], chx[kk], chy[kk], psi, 1,
                                    gx, gy, gcx, gcy, ghx, ghy, m);
                if (Px > 0) {
                    // sub-cells' canonical copies -> the canonical frame of cell k
                    for (int i = m0; i < m; i++) {
                        int ii = PPTBF_IX(i, 36);
                        gx[ii] = gx[ii] + ctx[kk];
                        gcx[ii] = gcx[ii] + ctx[kk];
                        gy[ii] = gy[ii] + cty[kk];
                        gcy[ii] = gcy[ii] + cty[kk];
                    }
                }
            }
            int n0 = n;
            pptbf_relax_append(gx, gy, gcx, gcy, ghx, ghy, m, nrelax, cx[k], cy[k], hx[k], hy[k],
                               px, py, qcx, qcy, qhx, qhy, n);
            if (Px > 0)
                pptbf_shift_range(n0, n, tx[k], ty[k], sx, sy);
        }
    }
}

// Pure power norm (|dx|^p + |dy|^p)^(1/p) (§4.6). p = 1 and p = 2 are evaluated as
// |dx| + |dy| and sqrt(dx*dx + dy*dy): what a correctly rounded pow gives.
float pptbf_pnorm(float dx, float dy, float p)
{
    float ax = fabs(dx), ay = fabs(dy);
    if (p == 2.0)
        return sqrt(ax * ax + ay * ay);
    if (p == 1.0)
        return ax + ay;
    return pptbf_pow(pptbf_pow(ax, p) + pptbf_pow(ay, p), 1.0 / p);
}

// Cell-aware distance D_c (§4.6) of q = (x1, y1) to the point (x2, y2) of cell (c, h); lp:
// its Lp part.
float pptbf_dc_lp(float x1, float y1, float x2, float y2, float cx, float cy, float hx,
                  float hy, float pn, float lam, output float lp)
{
    float dx = x1 - x2, dy = y1 - y2;
    lp = pptbf_pnorm(dx, dy, pn);
    if (lam == 0.0)
        return lp;             // (1 - 0)*lp + 0*max(e) = lp for finite e
    // e_x = (dx < 0) ? (-dx) / ((x2 - cx) + hx) : dx / ((cx + hx) - x2), with one division
    // (the divisor is selected first; |dx| differs from dx only in the sign of a zero, and a
    // zero e_x, e_y only occurs with lp = 0, where the sum is the same)
    float wx = (dx < 0.0) ? (x2 - cx) + hx : (cx + hx) - x2;
    float wy = (dy < 0.0) ? (y2 - cy) + hy : (cy + hy) - y2;
    float ex = fabs(dx) / wx;
    float ey = fabs(dy) / wy;
    float m = (ex > ey) ? ex : ey;
    return (1.0 - lam) * lp + lam * m;
}

float pptbf_dc(float x1, float y1, float x2, float y2, float cx, float cy, float hx, float hy,
               float pn, float lam)
{
    float lp;
    return pptbf_dc_lp(x1, y1, x2, y2, cx, cy, hx, hy, pn, lam, lp);
}

#endif  // PPTBF_POINTPROCESS_H
