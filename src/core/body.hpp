// Whole-arm rows on the robot's body spheres (constraints/body.py: ArmClearance, SelfClearance, the numpy
// reference, which documents them): joint-space rows (they write A and b directly) on the sphere points that
// kinematics.hpp computes each step (p, pdot = J_p v, J_p, drift_p).
//
// Distance rows, delta = p - c, rho = |delta|, n = delta / rho, ddelta = pdot - cdot (the obstacle's or the
// other sphere's rate), with s = -1 to keep out of a ball of radius R' and s = +1 to keep within one:
//   h = s (rho - R'), hdot = s n . ddelta, A = s n^T J, b = s (n . (drift - cddot) + (|ddelta|^2 - (n.ddelta)^2) / rho).
// At rho < 1e-12 (a sphere centre on the obstacle's centre) n is taken along ddelta, at rest along world x, and
// the curvature term is 0: as the keep-out Sphere row does (rows.hpp). Linear rows s . p <= d, grown by the
// sphere's radius: h = s . p + (r + margin) |s| - d, hdot = s . pdot - d_velocity, A = s^T J_p,
// b = s . drift_p - d_acceleration.
//
// Keep-out boxes [lo, hi] (BoxObstacle): h = (r + margin) - sd(p), sd the signed distance to the box: with
// e = p - clamp(p, lo, hi) and d = |e|, sd = d outside, -min_k min(p_k - lo_k, hi_k - p_k) inside; n = e / d
// outside, the nearest face's outward normal inside and wherever d < 1e-12 (faces within 1e-12 m of the
// smallest gap: the first of x-, x+, y-, y+, z-, z+); with dd = pdot - box velocity: hdot = -n . dd,
// A = -n^T J, b = -n . (drift - box acceleration) - (sum over the axes outside the slab of dd_k^2 - (n.dd)^2) / d
// (0 where d < 1e-12).
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "kinematics.hpp"
#include "rows.hpp"

namespace sfcore {

// One distance row: delta, ddelta and the relative drift (drift - cddot) of the point against the centre; J the
// point's (3, nv) Jacobian, minus J2's when not null (a pair of spheres).
inline void distance_row(double s, double R, const double* delta, const double* ddelta, const double* rel_drift,
                         const double* J, const double* J2, int nv, double* h, double* hdot, double* A, double* b) {
  const double dx = delta[0], dy = delta[1], dz = delta[2];
  const double rho = std::sqrt(dx * dx + dy * dy + dz * dz);
  const bool safe = rho >= 1e-12;  // (constraints/body.py: _CENTRE)
  const double inv = safe ? 1.0 / rho : 0.0;
  const double vv = ddelta[0] * ddelta[0] + ddelta[1] * ddelta[1] + ddelta[2] * ddelta[2];
  double nx, ny, nz;
  distance_normal(dx, dy, dz, inv, safe, ddelta, vv, nx, ny, nz);
  const double nv_ = nx * ddelta[0] + ny * ddelta[1] + nz * ddelta[2];
  *h = s * (rho - R);
  *hdot = s * nv_;
  const double gx = s * nx, gy = s * ny, gz = s * nz;
  for (int j = 0; j < nv; ++j) {
    if (J2 == nullptr)
      A[j] = gx * J[j] + gy * J[nv + j] + gz * J[2 * nv + j];
    else  // (the pair's Jacobian J_i - J_j first, as written)
      A[j] = gx * (J[j] - J2[j]) + gy * (J[nv + j] - J2[nv + j]) + gz * (J[2 * nv + j] - J2[2 * nv + j]);
  }
  *b = s * ((nx * rel_drift[0] + ny * rel_drift[1] + nz * rel_drift[2]) + (vv - nv_ * nv_) * inv);
}

// One keep-out box row (see the top of this file); lo, hi the box's corners at the row's time.
inline void box_row(double grow, const double* p, const double* lo, const double* hi, const double* dd,
                    const double* rel_drift, const double* J, int nv, double* h, double* hdot, double* A, double* b) {
  double e[3], gaps[6];
  for (int a = 0; a < 3; ++a) {
    e[a] = p[a] - std::min(std::max(p[a], lo[a]), hi[a]);
    gaps[2 * a] = p[a] - lo[a];
    gaps[2 * a + 1] = hi[a] - p[a];
  }
  const double d = std::sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
  double least = gaps[0];
  for (int k = 1; k < 6; ++k) least = std::min(least, gaps[k]);
  double n[3];
  double curv = 0.0;
  if (d >= 1e-12) {  // (constraints/body.py: _CENTRE)
    const double inv = 1.0 / d;
    for (int a = 0; a < 3; ++a) n[a] = e[a] * inv;
    const double nd = n[0] * dd[0] + n[1] * dd[1] + n[2] * dd[2];
    double out_dd = 0.0;  // dd^T D dd: the axes on which p is outside the box's slab
    for (int a = 0; a < 3; ++a) out_dd += e[a] != 0.0 ? dd[a] * dd[a] : 0.0;
    curv = (out_dd - nd * nd) * inv;
  } else {  // inside, or on the surface: the nearest face (ties within 1e-12 m: the first; constraints/body.py)
    int face = 0;
    while (face < 5 && !(gaps[face] <= least + 1e-12)) ++face;
    n[0] = n[1] = n[2] = 0.0;
    n[face / 2] = face % 2 == 0 ? -1.0 : 1.0;
  }
  const double sd = d > 0.0 ? d : -least;
  *h = grow - sd;
  *hdot = -(n[0] * dd[0] + n[1] * dd[1] + n[2] * dd[2]);
  for (int j = 0; j < nv; ++j) A[j] = -(n[0] * J[j] + n[1] * J[nv + j] + n[2] * J[2 * nv + j]);
  *b = -((n[0] * rel_drift[0] + n[1] * rel_drift[1] + n[2] * rel_drift[2]) + curv);
}

// An obstacle of ArmClearance: its rows (k of them) against every sphere. Its geometry is read by pointer from
// the constraint's own arrays (kept alive by the bindings): a moving obstacle's live centre / offset and rates.
struct Obstacle {
  enum Kind { KEEP_OUT = 0, KEEP_IN = 1, LINEAR = 2, BOX = 3 };
  int kind = KEEP_OUT;
  int k = 0;
  const double *C = nullptr, *Cv = nullptr, *Ca = nullptr, *R = nullptr;  // spheres: (k, 3) x 3, (k,)
  const double *lo = nullptr, *hi = nullptr, *bv = nullptr, *ba = nullptr; // a keep-out box: (3,) x 4
  std::vector<double> S, Snorm;                                           // linear: (k, 3), |s| (k,)
  const double *d = nullptr, *dv = nullptr, *da = nullptr;                // linear: (k,) x 3
};

// ArmClearance: obstacle-row-major (for each obstacle row, every sphere).
struct ArmRows {
  int body = 0, n = 0, nv = 0;
  double margin = 0.0;
  std::vector<Obstacle> obstacles;
  int size() const {
    int m = 0;
    for (const Obstacle& o : obstacles) m += o.k * n;
    return m;
  }
  void prepare(RowView) const {}
  void evaluate(const Frame& f, RowView out) const {
    const BodyPoints& pts = (*f.bodies)[body];
    const double t = f.ahead, half_t2 = 0.5 * t * t;
    int row = 0;
    for (const Obstacle& o : obstacles) {
      for (int q = 0; q < o.k; ++q) {
        for (int i = 0; i < n; ++i, ++row) {
          const double* p = &pts.p[3 * i];
          const double* pd = &pts.pdot[3 * i];
          const double* dr = &pts.drift[3 * i];
          const double grow = pts.radius[i] + margin;
          double* A = out.G + static_cast<std::ptrdiff_t>(row) * out.stride;
          if (o.kind == Obstacle::LINEAR) {
            const double* s = &o.S[3 * q];
            // at a predicted pose (ahead = t): the offset where its motion takes it, d + t d' + t^2 / 2 d''
            const double d = t == 0.0 ? o.d[q] : o.d[q] + t * o.dv[q] + half_t2 * o.da[q];
            const double dv = t == 0.0 ? o.dv[q] : o.dv[q] + t * o.da[q];
            out.h[row] = (s[0] * p[0] + s[1] * p[1] + s[2] * p[2]) + grow * o.Snorm[q] - d;
            out.hdot[row] = (s[0] * pd[0] + s[1] * pd[1] + s[2] * pd[2]) - dv;
            const double* J = pts.J(i, nv);
            for (int j = 0; j < nv; ++j) A[j] = s[0] * J[j] + s[1] * J[nv + j] + s[2] * J[2 * nv + j];
            out.c[row] = (s[0] * dr[0] + s[1] * dr[1] + s[2] * dr[2]) - o.da[q];
            continue;
          }
          if (o.kind == Obstacle::BOX) {
            double lo[3], hi[3], dd[3], rd[3];  // (a predicted pose: corners + t v + t^2 / 2 a, moving at v + t a)
            for (int a = 0; a < 3; ++a) {
              lo[a] = t == 0.0 ? o.lo[a] : o.lo[a] + t * o.bv[a] + half_t2 * o.ba[a];
              hi[a] = t == 0.0 ? o.hi[a] : o.hi[a] + t * o.bv[a] + half_t2 * o.ba[a];
              dd[a] = pd[a] - (t == 0.0 ? o.bv[a] : o.bv[a] + t * o.ba[a]);
              rd[a] = dr[a] - o.ba[a];
            }
            box_row(grow, p, lo, hi, dd, rd, pts.J(i, nv), nv, out.h + row, out.hdot + row, A, out.c + row);
            continue;
          }
          const double* ca = &o.Ca[3 * q];
          double c[3], cv[3];  // (a predicted pose: the centre c + t c' + t^2 / 2 c'', moving at c' + t c'')
          for (int a = 0; a < 3; ++a) {
            c[a] = t == 0.0 ? o.C[3 * q + a] : o.C[3 * q + a] + t * o.Cv[3 * q + a] + half_t2 * ca[a];
            cv[a] = t == 0.0 ? o.Cv[3 * q + a] : o.Cv[3 * q + a] + t * ca[a];
          }
          const double delta[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
          const double dd[3] = {pd[0] - cv[0], pd[1] - cv[1], pd[2] - cv[2]};
          const double rd[3] = {dr[0] - ca[0], dr[1] - ca[1], dr[2] - ca[2]};
          const bool in = o.kind == Obstacle::KEEP_IN;
          distance_row(in ? 1.0 : -1.0, in ? o.R[q] - grow : o.R[q] + grow, delta, dd, rd, pts.J(i, nv), nullptr, nv,
                       out.h + row, out.hdot + row, A, out.c + row);
        }
      }
    }
  }
};

// SelfClearance: one keep-out row per pair (i, j) of spheres of one body, h = (r_i + r_j + margin) - |p_i - p_j|.
struct SelfRows {
  int body = 0, nv = 0;
  double margin = 0.0;
  std::vector<int> pairs;  // (P, 2)
  int size() const { return static_cast<int>(pairs.size() / 2); }
  void prepare(RowView) const {}
  void evaluate(const Frame& f, RowView out) const {
    const BodyPoints& pts = (*f.bodies)[body];
    for (int k = 0; k < size(); ++k) {
      const int i = pairs[2 * k], j = pairs[2 * k + 1];
      const double *pi = &pts.p[3 * i], *pj = &pts.p[3 * j];
      const double *vi = &pts.pdot[3 * i], *vj = &pts.pdot[3 * j];
      const double *ai = &pts.drift[3 * i], *aj = &pts.drift[3 * j];
      const double delta[3] = {pi[0] - pj[0], pi[1] - pj[1], pi[2] - pj[2]};
      const double dd[3] = {vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]};
      const double rd[3] = {ai[0] - aj[0], ai[1] - aj[1], ai[2] - aj[2]};
      distance_row(-1.0, pts.radius[i] + pts.radius[j] + margin, delta, dd, rd, pts.J(i, nv), pts.J(j, nv), nv,
                   out.h + k, out.hdot + k, out.G + static_cast<std::ptrdiff_t>(k) * out.stride, out.c + k);
    }
  }
};

}  // namespace sfcore
