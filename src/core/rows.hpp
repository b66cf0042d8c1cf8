// Constraint rows h(x) <= 0 of the controlled frame: each block writes h, hdot, the frame-space gradient G
// (hdot = G [v; w]) and the curvature c = (d/dt G) [v; w] of its rows. The formulas are those of the numpy
// constraints (safetyfilter/constraints/*.py), which document them; the numpy engine is the reference.
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace sfcore {

// every a_i and b_i finite: x - x is 0 exactly where x is finite, NaN where it is inf or NaN, and a sum with a
// NaN is NaN (no branch per row; the rows of a step are finite but for a broken state)
inline bool all_finite(const double* a, const double* b, int m) {
  int i = 0;
  double acc = 0.0;
#if defined(__SSE2__)
  __m128d v = _mm_setzero_pd();
  for (; i + 2 <= m; i += 2) {
    const __m128d x = _mm_loadu_pd(a + i), y = _mm_loadu_pd(b + i);
    v = _mm_add_pd(v, _mm_add_pd(_mm_sub_pd(x, x), _mm_sub_pd(y, y)));
  }
  double lanes[2];
  _mm_storeu_pd(lanes, v);
  acc = lanes[0] + lanes[1];
#endif
  for (; i < m; ++i) acc += (a[i] - a[i]) + (b[i] - b[i]);
  return acc == 0.0;
}

#if defined(__SSE2__)
// A_i x for the four rows i..i+3 of the row-major A (m, nu): rows i, i+1 in s01's lanes, i+2, i+3 in s23's, each
// row's sum in j order from 0.0 (the plain loop's bits)
inline void four_rows_times(const double* A, int i, int nu, const double* x, __m128d& s01, __m128d& s23) {
  const double* a0 = A + static_cast<std::ptrdiff_t>(i) * nu;
  const double* a1 = a0 + nu;
  const double* a2 = a1 + nu;
  const double* a3 = a2 + nu;
  s01 = _mm_setzero_pd();
  s23 = _mm_setzero_pd();
  for (int j = 0; j < nu; ++j) {
    const __m128d xj = _mm_set1_pd(x[j]);
    s01 = _mm_add_pd(s01, _mm_mul_pd(_mm_set_pd(a1[j], a0[j]), xj));
    s23 = _mm_add_pd(s23, _mm_mul_pd(_mm_set_pd(a3[j], a2[j]), xj));
  }
}
#endif

// out_i = sum_j A_ij x_j (+ b_i when b is given) over the m rows of the row-major A (m, nu): each row's sum in
// j order from 0.0, as the plain loop `s = 0; s += a_j x_j` rounds it (the same bits), four rows at a time in
// SSE2's lanes where there is SSE2 (A is read once per call: it is the cost, 1000 rows of 6 are 48 kB)
inline void rows_times(const double* A, int m, int nu, const double* x, const double* b, double* out) {
  int i = 0;
#if defined(__SSE2__)
  for (; i + 4 <= m; i += 4) {
    __m128d s01, s23;
    four_rows_times(A, i, nu, x, s01, s23);
    if (b != nullptr) {
      s01 = _mm_add_pd(s01, _mm_loadu_pd(b + i));
      s23 = _mm_add_pd(s23, _mm_loadu_pd(b + i + 2));
    }
    _mm_storeu_pd(out + i, s01);
    _mm_storeu_pd(out + i + 2, s23);
  }
#endif
  for (; i < m; ++i) {
    const double* a = A + static_cast<std::ptrdiff_t>(i) * nu;
    double s = 0.0;
    for (int j = 0; j < nu; ++j) s += a[j] * x[j];
    out[i] = b != nullptr ? s + b[i] : s;
  }
}

// The unit normal of a distance row: (dx, dy, dz) / rho (inv = 1 / rho) off the centre; on it (!safe) along the
// relative velocity w (|w|^2 = ww: the one-sided rate), at rest along world x. (The sphere rows, the body rows.)
inline void distance_normal(double dx, double dy, double dz, double inv, bool safe, const double* w, double ww,
                            double& nx, double& ny, double& nz) {
  nx = dx * inv; ny = dy * inv; nz = dz * inv;
  if (safe) return;
  const double speed = std::sqrt(ww);
  if (speed > 0.0) {
    nx = w[0] / speed; ny = w[1] / speed; nz = w[2] / speed;
  } else {
    nx = 1.0; ny = 0.0; nz = 0.0;
  }
}

struct BodyPoints;  // kinematics.hpp: the body spheres' points of the step

// The frame of one step: position p, orientation as a unit quaternion q = (w, x, y, z) or a rotation matrix R
// (row-major), twist [v; w] (world frame); on a manipulator also the joint position and velocity.
struct Frame {
  const double* p = nullptr;
  const double* q = nullptr;
  const double* R = nullptr;
  const double* twist = nullptr;
  const double* qpos = nullptr;
  const double* qvel = nullptr;
  double ahead = 0.0;  // seconds after the step's time (the prediction's poses: T, 2 T): where moving geometry is
  const std::vector<BodyPoints>* bodies = nullptr;  // on a manipulator whose kinematics the core computes

  // R e, as FrameKinematics.rotate: from the quaternion v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
  void rotate(const double e[3], double out[3]) const {
    if (q == nullptr) {
      for (int i = 0; i < 3; ++i) out[i] = R[3 * i] * e[0] + R[3 * i + 1] * e[1] + R[3 * i + 2] * e[2];
      return;
    }
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    const double tx = 2 * (y * e[2] - z * e[1]), ty = 2 * (z * e[0] - x * e[2]), tz = 2 * (x * e[1] - y * e[0]);
    out[0] = e[0] + w * tx + y * tz - z * ty;
    out[1] = e[1] + w * ty + z * tx - x * tz;
    out[2] = e[2] + w * tz + x * ty - y * tx;
  }
};

// Views of one block's rows in the stacked arrays: h, hdot (size), G (size x 6, row-major), c (size).
struct RowView {
  double* h;
  double* hdot;
  double* G;  // row stride 6 (task rows) or nu (joint rows write A directly)
  double* c;
  int stride;
};

// h = S p - d(t) (boxes and half-spaces): G = [S, 0] constant, c = -d_acceleration. The offset and its rates
// are read through pointers to the constraint's live arrays (constraints/cartesian.py: update() writes them in
// place; the binding keeps them alive), so an update reaches the next step. At t = ahead seconds after the step
// the offset is d + t dv + (t^2 / 2) da, its rate dv + t da.
struct LinearRows {
  std::vector<double> S;  // (k, 3) row-major: fixed at construction
  const double* d = nullptr;
  const double* dv = nullptr;
  const double* da = nullptr;
  int k = 0;
  int size() const { return k; }
  void prepare(RowView r) const {
    for (int i = 0; i < size(); ++i) {
      double* g = r.G + i * r.stride;
      g[0] = S[3 * i]; g[1] = S[3 * i + 1]; g[2] = S[3 * i + 2];
      g[3] = g[4] = g[5] = 0.0;
      r.c[i] = 0.0 - da[i];
    }
  }
  void evaluate(const Frame& f, RowView r) const {
    const double t = f.ahead;
    // the frame's numbers in locals (the stores into the rows could alias them: they would be read anew per row)
    const double p0 = f.p[0], p1 = f.p[1], p2 = f.p[2];
    const double v0 = f.twist[0], v1 = f.twist[1], v2 = f.twist[2];
    const double* Sp = S.data();
    double *h = r.h, *hdot = r.hdot, *c = r.c;
    const int n = size();
    if (t == 0.0) {
      for (int i = 0; i < n; ++i) {
        const double* s = Sp + 3 * i;
        h[i] = (s[0] * p0 + s[1] * p1 + s[2] * p2) - d[i];
        hdot[i] = (s[0] * v0 + s[1] * v1 + s[2] * v2) - dv[i];
        c[i] = 0.0 - da[i];
      }
      return;
    }
    for (int i = 0; i < n; ++i) {
      const double* s = Sp + 3 * i;
      const double sp = s[0] * p0 + s[1] * p1 + s[2] * p2;
      const double sv = s[0] * v0 + s[1] * v1 + s[2] * v2;
      h[i] = sp - (d[i] + t * dv[i] + (0.5 * t * t) * da[i]);
      hdot[i] = sv - (dv[i] + t * da[i]);
      c[i] = 0.0 - da[i];
    }
  }
};

// Spheres (constraints/cartesian.py: Sphere), relative to centres that may move: delta = p - c(t),
// w = v - c'(t) (c(t) = c + t c' + (t^2 / 2) c'', t = ahead). Keep in: h = f(rho) - r with f the distance
// outside the centre zone and (rho^2 + z^2) / (2 z) inside it, gradient delta / max(rho, z), curvature |w|^2 / z
// in the zone and (|w|^2 - (n.w)^2) / rho outside. Keep out: h = r - rho, gradient -n (at the centre n along
// w, at rest world x), curvature -(|w|^2 - (n.w)^2) / rho. Both: c = curvature - G . c''. The centres and their
// motion are read through pointers to the constraint's live arrays (update() writes them in place).
struct SphereRows {
  std::vector<double> r, zone;  // (k,), (k,): zone 0 for keep-out
  const double* C = nullptr;    // (k, 3) live
  const double* V = nullptr;    // (k, 3) live
  const double* Acc = nullptr;  // (k, 3) live
  double sign = 1.0;            // +1 keep in, -1 keep out
  int size() const { return static_cast<int>(r.size()); }
  void prepare(RowView) const {}
  void evaluate(const Frame& f, RowView out) const {
    const double t = f.ahead, half_t2 = 0.5 * t * t;
    for (int i = 0; i < size(); ++i) {
      const double* c = C + 3 * i;
      const double* cv = V + 3 * i;
      const double* ca = Acc + 3 * i;
      double cx = c[0], cy = c[1], cz = c[2], vx = cv[0], vy = cv[1], vz = cv[2];
      if (t != 0.0) {
        cx = cx + t * cv[0] + half_t2 * ca[0]; cy = cy + t * cv[1] + half_t2 * ca[1];
        cz = cz + t * cv[2] + half_t2 * ca[2];
        vx = vx + t * ca[0]; vy = vy + t * ca[1]; vz = vz + t * ca[2];
      }
      const double w[3] = {f.twist[0] - vx, f.twist[1] - vy, f.twist[2] - vz};
      const double ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
      const double dx = f.p[0] - cx, dy = f.p[1] - cy, dz = f.p[2] - cz;
      const double rho = std::sqrt(dx * dx + dy * dy + dz * dz);
      double* g = out.G + i * out.stride;
      g[3] = g[4] = g[5] = 0.0;
      if (sign > 0.0) {
        const double z = zone[i];
        const double prof = rho < z ? (rho * rho + z * z) / (2.0 * z) : rho;
        out.h[i] = (prof - r[i]) * sign;
        const double inv = 1.0 / std::max(rho, z);
        g[0] = dx * inv; g[1] = dy * inv; g[2] = dz * inv;
        const double nw = g[0] * w[0] + g[1] * w[1] + g[2] * w[2];
        out.hdot[i] = nw;
        out.c[i] = (ww - (rho >= z ? nw * nw : 0.0)) * inv - (g[0] * ca[0] + g[1] * ca[1] + g[2] * ca[2]);
        continue;
      }
      out.h[i] = (rho - r[i]) * sign;
      const bool safe = rho > 1e-12;
      const double inv = safe ? 1.0 / rho : 0.0;
      double nx, ny, nz;
      distance_normal(dx, dy, dz, inv, safe, w, ww, nx, ny, nz);
      const double nw = nx * w[0] + ny * w[1] + nz * w[2];
      out.hdot[i] = nw * sign;
      g[0] = nx * sign; g[1] = ny * sign; g[2] = nz * sign;
      out.c[i] = ((ww - nw * nw) * inv) * sign - (g[0] * ca[0] + g[1] * ca[1] + g[2] * ca[2]);
    }
  }
};

// The orientation cone with its axis zone and far row (constraints/orientation.py: OrientationCone).
struct ConeRows {
  double axis[3], ref[3], across[3];
  double max_angle = 0.0, zone = 0.0;
  bool far = true;
  int size() const { return far ? 2 : 1; }
  void prepare(RowView) const {}
  void evaluate(const Frame& f, RowView out) const {
    double y[3];
    f.rotate(axis, y);
    const double rx = ref[0], ry = ref[1], rz = ref[2];
    double cx = ry * y[2] - rz * y[1], cy = rz * y[0] - rx * y[2], cz = rx * y[1] - ry * y[0];
    double s = std::sqrt(cx * cx + cy * cy + cz * cz);
    const double alpha = std::atan2(s, rx * y[0] + ry * y[1] + rz * y[2]);
    const double z = zone;
    const bool inside = alpha < z;
    double fv, fp, fpp;
    if (inside) {
      fv = (alpha * alpha + z * z) / (2.0 * z); fp = alpha / z; fpp = 1.0 / z;
    } else {
      fv = alpha; fp = 1.0; fpp = 0.0;
    }
    out.h[0] = fv - max_angle;
    if (far) out.h[1] = -fv - max_angle + 2.0 * z;
    const double wx = f.twist[3], wy = f.twist[4], wz = f.twist[5];
    const double ux = wy * y[2] - wz * y[1], uy = wz * y[0] - wx * y[2], uz = wx * y[1] - wy * y[0];
    const double dx = ry * uz - rz * uy, dy = rz * ux - rx * uz, dz = rx * uy - ry * ux;
    const double wd = wx * dx + wy * dy + wz * dz;
    constexpr double degenerate = 1e-9;
    if (s < degenerate && !inside && alpha > 1.0) {  // alpha = pi: a fixed direction across r
      cx = across[0]; cy = across[1]; cz = across[2];
      s = 1.0;
    }
    double* g0 = out.G;
    double* g1 = out.G + out.stride;
    if (s < degenerate) {
      for (int i = 0; i < size(); ++i) {
        out.hdot[i] = 0.0;
        double* g = out.G + i * out.stride;
        g[3] = g[4] = g[5] = 0.0;
      }
      out.c[0] = inside ? wd / z : 0.0;
      if (far) out.c[1] = -out.c[0];
      return;
    }
    const double nx = cx / s, ny = cy / s, nz = cz / s;
    const double nd = nx * dx + ny * dy + nz * dz;
    const double nw = nx * wx + ny * wy + nz * wz;
    const double curv = fpp * nw * nw + fp * (wd - nw * nd) / s;
    const double gx = fp * nx, gy = fp * ny, gz = fp * nz;
    out.hdot[0] = fp * nw;
    g0[3] = gx; g0[4] = gy; g0[5] = gz;
    out.c[0] = curv;
    if (far) {
      out.hdot[1] = -out.hdot[0];
      g1[3] = -gx; g1[4] = -gy; g1[5] = -gz;
      out.c[1] = -curv;
    }
  }
};

// Joint position or velocity limits: h = s x[gather] - d, hdot = s v[col] (position rows) or 0 (velocity
// rows, relative degree 1); A = s e_col and b = 0 are constant (written once by the numpy allocation).
struct JointRows {
  std::vector<int> gather, col;
  std::vector<double> sign, offset;
  bool velocity = false;  // x = v (rate rows) instead of x = q
  int size() const { return static_cast<int>(sign.size()); }
  void prepare(RowView) const {}
  void evaluate(const Frame& f, RowView r) const {
    const double* x = velocity ? f.qvel : f.qpos;
    for (int i = 0; i < size(); ++i) {
      r.h[i] = sign[i] * x[gather[i]] - offset[i];
      r.hdot[i] = velocity ? 0.0 : sign[i] * f.qvel[col[i]];
    }
  }
};

}  // namespace sfcore
