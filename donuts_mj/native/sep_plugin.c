// SEP magnets inside the MuJoCo step: the passive-force engine plugin "donuts.sep".
//
// The force law is donuts_mj.sep's reference law (sep_forces; its fast form is
// SEPForceField._pairs_numpy and the numba kernel _sep_numba.pair_sums, whose arithmetic
// law_dipole_pair repeats operation by operation): every SEP is a point dipole falloff_m behind
// its face, with moment level * m0 * sqrt(pull factor) along the outward normal; the full planar
// dipole-dipole force and torque between SEPs of different groups, plus the induced ("ferrous")
// response of each SEP's soft part weighted by (1 - |level|) + cap_soft_fraction * |level|; pair
// distances below clamp_fraction * 2 falloff_m are evaluated at that distance (the torques then
// balanced against the true lever arm); pairs at or beyond cutoff_m are dropped.
//
// Application: the force of every SEP and its torque about the SEP's dipole point are moved to
// the centre of mass of the SEP's segment body (the convention of Simulation._apply_sep_forces:
// z torque = arm x force + torque, arm from the COM to the dipole point; in a planar model, only
// slides and z hinges, the x/y torques move no dof and are left out exactly) and added to
// qfrc_passive through the body's Jacobian (mj_applyFT, evaluated sparsely along the body's dof
// chain).
//
// Model side (donuts_mj.native.add_sep_plugin writes it):
//   * one plugin instance of "donuts.sep" with the config attributes below;
//   * SEP k of module i is the site m{i:02d}_sep_{k:02d};
//   * its level is the ctrl of the actuator of the same name (a general actuator of zero gain:
//     it holds the level and exerts nothing), clamped to [-1, 1];
//   * plugin state: one pull factor per SEP (module-major), F_sep / pull_at_contact_N, 1 after
//     reset; a per-simulation SEP strength spread without recompiling.
//
// Extension point for a second force law (e.g. a law tabulated from FEM, stored as MuJoCo custom
// numeric data): write a sep_law (setup reads its data from the model and config, prepare makes
// the per-SEP coefficients from level and pull factor, pair returns the pair's force and torques in
// the pair frame) and add it to kLaws; the config attribute "law" selects it by name. The pair
// search, the clamp/cutoff handling around it, the sums and the application to qfrc_passive are
// shared.

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <mujoco/mujoco.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define NSEG 12            // SEPs per module (donuts_mj.params.N_SEGMENTS)
#define NCOEF 4            // per-SEP law coefficients
#define PLUGIN_NAME "donuts.sep"

//---------------------------------- configuration -------------------------------------------------

static const char* kAttributes[] = {
  "modules",            // number of modules N (sites and actuators m00_sep_00 ... m{N-1}_sep_11)
  "law",                // force law by name ("dipole", "table")
  "pull_at_contact_N",  // SEPParams fields, as Python writes them (repr: exact round trip)
  "falloff_m",
  "ferrous_fraction",
  "cap_soft_fraction",
  "cutoff_m",
  "clamp_fraction",     // donuts_mj.sep.CLAMP_FRACTION
  "groups",             // optional: one interaction group per SEP (module-major); default: module
  "skin_m",             // neighbour-list margin (donuts_mj.sep.DEFAULT_SKIN_M; only speed depends on it)
  "table",              // table law: name of the custom numeric field holding the table ("sep_table")
};
enum { ATTR_MODULES, ATTR_LAW, ATTR_PULL, ATTR_FALLOFF, ATTR_FERROUS, ATTR_CAPSOFT, ATTR_CUTOFF,
       ATTR_CLAMP, ATTR_GROUPS, ATTR_SKIN, ATTR_TABLE, NATTR };

//---------------------------------- force laws ----------------------------------------------------

typedef struct {
  // physical parameters (config)
  double pull_N, falloff_m, ferrous, cap_soft, cutoff_m, clamp, skin_m;
  // derived constants, computed as donuts_mj.sep computes them
  double d0;       // m, dipole depth behind the face
  double m0;       // A m^2, moment of a fully polarised SEP at pull factor 1
  double k_soft;   // A m^2 / T, induced moment per field of a fully soft SEP
  double k1, k3;   // mu0 / 4 pi, 3 mu0 / 4 pi
  double rmin;     // m, clamp distance
  double inv_rmin; // 1 / rmin
  // table law (law_table_setup): a copy of the model's numeric table and views into it
  double* tdata;   // malloc'd copy (freed with the instance data)
  double strength; // pull_at_contact_N / plate pull of the table (SEPParams.table_strength)
  double J, q, lp, cd, soft, width, sref_a, sref_b, alpha[3], blend[6];
  int axis, k_h, k_psi, n_c, n_th, n_tp, n_h, n_p;
  const double *c_nodes, *t_h, *t_psi, *self_V, *self_D, *cross_V, *cross_D;
} sep_law_params;

typedef struct {
  const char* name;
  // read law-specific data (config, custom numeric fields); 0 on success, else -1 after mju_warning
  int (*setup)(sep_law_params* p, const mjModel* m, int instance);
  // per-SEP coefficients from level (in [-1, 1]) and pull factor
  void (*prepare)(const sep_law_params* p, double level, double pull_factor, double coef[NCOEF]);
  // pair of SEPs a -> b: dist (m, 0 < dist < cutoff) and inv_dist = 1 / dist, the unit normals
  // of a and b in the pair frame (u along a -> b, v = z x u): na = (nau, nav), nb = (nbu, nbv);
  // out: force on b in the pair frame (out[0] along u, out[1] along v; a gets minus it) and the
  // torques on a and b about their dipole points (out[2], out[3]). The law applies the contact
  // clamp to the distance itself; the torque balancing of clamped pairs is done by the caller.
  void (*pair)(const sep_law_params* p, const double ca[NCOEF], const double cb[NCOEF], double dist,
               double inv_dist, double nau, double nav, double nbu, double nbv, double out[4]);
} sep_law;

// dipole law (donuts_mj.sep): coef = (permanent moment, soft response)
static int law_dipole_setup(sep_law_params* p, const mjModel* m, int instance) {
  (void)p; (void)m; (void)instance;
  return 0;
}

static void law_dipole_prepare(const sep_law_params* p, double level, double pull_factor,
                               double coef[NCOEF]) {
  double a = fabs(level);
  double lm = level * p->m0;
  if (pull_factor != 1.0) {
    lm *= sqrt(pull_factor);
  }
  coef[0] = lm;                                            // A m^2
  coef[1] = ((1.0 - a) + p->cap_soft * a) * p->k_soft;     // A m^2 / T
  coef[2] = coef[3] = 0.0;
}

// the arithmetic of donuts_mj._sep_numba.pair_sums for one pair, operation by operation
static void law_dipole_pair(const sep_law_params* p, const double ca[NCOEF], const double cb[NCOEF],
                            double dist, double inv_dist, double nau, double nav, double nbu,
                            double nbv, double out[4]) {
  double z0r = nau * ca[0], z0i = nav * ca[0];
  double z1r = nbu * cb[0], z1i = nbv * cb[0];
  // 1 / max(dist, rmin), the same value as the kernel's (1 / dist is computed once, by the caller)
  double inv_d = dist > p->rmin ? inv_dist : p->inv_rmin;
  double inv_d3 = inv_d * inv_d * inv_d;
  double c3 = p->k1 * inv_d3;
  double c4 = p->k3 * (inv_d3 * inv_d);
  // induced moments: soft * c3 * (2 m_u, -m_v) of the other member's permanent moment
  double s0 = ca[1] * c3, s1 = cb[1] * c3;
  double i0r = (z1r + z1r) * s0, i0i = (-z1i) * s0;
  double i1r = (z0r + z0r) * s1, i1i = (-z0i) * s1;
  double t0r = z0r + i0r, t0i = z0i + i0i;
  double t1r = z1r + i1r, t1i = z1i + i1i;
  // f = c4 * (conj(i0 i1 - t0 t1) + (Re i0 Re i1 - Re t0 Re t1)): total moments without the
  // induced-induced term
  double pr = (i0r * i1r - i0i * i1i) - (t0r * t1r - t0i * t1i);
  double pi = (i0r * i1i + i0i * i1r) - (t0r * t1i + t0i * t1r);
  out[0] = c4 * (pr + (i0r * i1r - t0r * t1r));
  out[1] = c4 * (-pi);
  // torques on the permanent moments from the other's total moment
  out[2] = -(((z0r * t1i + z0i * t1r) + z0i * t1r) * c3);
  out[3] = -(((z1r * t0i + z1i * t0r) + z1i * t0r) * c3);
}

// table law (donuts_mj.magnetics.law, the FEM law): the arithmetic of the numba kernel
// donuts_mj.magnets._numba.table_pair, itself pair_forces_scalar operation by operation.
//
// Model data: the custom numeric field named by the config attribute "table" (written by
// donuts_mj.native.add_sep_plugin, layout donuts_mj.native.TABLE_HEADER): 25 header numbers
//   format (1), plate_pull_N, J_full_T, q_Am, pole_spacing_mm, centre_depth_mm, moment_axis,
//   soft_mm, face_width_mm, alpha (3), sref_a_mm, sref_b_mm, k_h, k_psi, n_c, n_t_h, n_t_psi,
//   blend (6)
// then c_nodes (n_c), t_h (n_t_h), t_psi (n_t_psi) and self_V, self_D, cross_V, cross_D, each
// (n_c, n_t_h - k_h - 1, n_t_psi - k_psi - 1) in C order. coef[0] = level * sqrt(strength *
// pull factor): the table's energy is a quadratic form in the polarisations (linear steel), so a
// pull factor f scales the pair's cross term by sqrt(fa fb) and its induced terms by fa, fb.
// The forces act at the face points (d0 = 0) and there is no clamp (rmin = 0): below contact
// the law continues linearly by itself.
#define TABLE_NHEAD 25
#define TABLE_MAXK 3

static int law_table_setup(sep_law_params* p, const mjModel* m, int instance) {
  const char* name = mj_getPluginConfig(m, instance, kAttributes[ATTR_TABLE]);
  if (!name || !*name) name = "sep_table";
  int id = mj_name2id(m, mjOBJ_NUMERIC, name);
  if (id < 0) {
    mju_warning("%s: law 'table' needs the custom numeric field '%s' (add_sep_plugin writes it)",
                PLUGIN_NAME, name);
    return -1;
  }
  int size = m->numeric_size[id];
  const mjtNum* src = m->numeric_data + m->numeric_adr[id];
  if (size < TABLE_NHEAD || src[0] != 1.0) {
    mju_warning("%s: numeric '%s' is not an SEP table of format 1", PLUGIN_NAME, name);
    return -1;
  }
  int k_h = (int)src[14], k_psi = (int)src[15], n_c = (int)src[16], n_th = (int)src[17],
      n_tp = (int)src[18];
  int n_h = n_th - k_h - 1, n_p = n_tp - k_psi - 1;
  long want = TABLE_NHEAD + (long)n_c + n_th + n_tp + 4L * n_c * (n_h > 0 ? n_h : 0) * (n_p > 0 ? n_p : 0);
  if (k_h < 0 || k_h > TABLE_MAXK || k_psi < 0 || k_psi > TABLE_MAXK || n_c < 2 || n_h < 1 ||
      n_p < 1 || size != want || !(src[1] > 0)) {
    mju_warning("%s: numeric '%s': inconsistent SEP table (size %d, expected %ld)", PLUGIN_NAME,
                name, size, want);
    return -1;
  }
  p->tdata = (double*)malloc(sizeof(double) * size);
  if (!p->tdata) {
    mju_warning("%s: out of memory", PLUGIN_NAME);
    return -1;
  }
  for (int i = 0; i < size; i++) p->tdata[i] = src[i];
  const double* h = p->tdata;
  p->strength = p->pull_N / h[1];
  p->J = h[2];
  p->q = h[3];
  p->lp = h[4];
  p->cd = h[5];
  p->axis = (int)h[6];
  p->soft = h[7];
  p->width = h[8];
  for (int i = 0; i < 3; i++) p->alpha[i] = h[9 + i];
  p->sref_a = h[12];
  p->sref_b = h[13];
  p->k_h = k_h;
  p->k_psi = k_psi;
  p->n_c = n_c;
  p->n_th = n_th;
  p->n_tp = n_tp;
  p->n_h = n_h;
  p->n_p = n_p;
  for (int i = 0; i < 6; i++) p->blend[i] = h[19 + i];
  const double* a = h + TABLE_NHEAD;
  p->c_nodes = a;
  p->t_h = a + n_c;
  p->t_psi = a + n_c + n_th;
  int blk = n_c * n_h * n_p;
  p->self_V = a + n_c + n_th + n_tp;
  p->self_D = p->self_V + blk;
  p->cross_V = p->self_D + blk;
  p->cross_D = p->cross_V + blk;
  // forces at the face points, no clamp
  p->d0 = 0.0;
  p->rmin = 0.0;
  p->inv_rmin = 0.0;
  return 0;
}

static void law_table_prepare(const sep_law_params* p, double level, double pull_factor,
                              double coef[NCOEF]) {
  coef[0] = level * sqrt(p->strength * pull_factor);
  coef[1] = coef[2] = coef[3] = 0.0;
}

// B-spline basis of degree k at x (donuts_mj.magnetics.law._basis_scalar); returns the span
static int bspline_basis(const double* t, int nt, int k, double x, double* N, double* dN) {
  double left[TABLE_MAXK + 1], right[TABLE_MAXK + 1], Nkm1[TABLE_MAXK + 1];
  int n = nt - k - 1;
  int outside = x < t[k] || x > t[n];
  if (x < t[k]) x = t[k];
  if (x > t[n]) x = t[n];
  int span = k;
  while (span < n - 1 && t[span + 1] <= x) span++;
  for (int j = 0; j <= k; j++) {
    N[j] = 0.0;
    Nkm1[j] = 0.0;
  }
  N[0] = 1.0;
  if (k == 0) Nkm1[0] = 1.0;
  for (int j = 1; j <= k; j++) {
    left[j] = x - t[span + 1 - j];
    right[j] = t[span + j] - x;
    if (j == k) {
      for (int r = 0; r <= k; r++) Nkm1[r] = N[r];
    }
    double saved = 0.0;
    for (int r = 0; r < j; r++) {
      double den = right[r + 1] + left[j - r];
      double temp = den > 0.0 ? N[r] / den : 0.0;
      N[r] = saved + right[r + 1] * temp;
      saved = left[j - r] * temp;
    }
    N[j] = saved;
  }
  for (int j = 0; j <= k; j++) {
    int i = span - k + j;
    double a = 0.0;
    if (k >= 1) {
      if (j >= 1) {
        double d = t[i + k] - t[i];
        if (d > 0.0) a += Nkm1[j - 1] / d;
      }
      if (j <= k - 1) {
        double d = t[i + k + 1] - t[i + 1];
        if (d > 0.0) a -= Nkm1[j] / d;
      }
    }
    dN[j] = outside ? 0.0 : k * a;
  }
  return span;
}

static void smooth5(double x, double* w, double* dw) {
  if (x <= 0.0) {
    *w = 0.0;
    *dw = 0.0;
  } else if (x >= 1.0) {
    *w = 1.0;
    *dw = 0.0;
  } else {
    *w = x * x * x * (x * (6.0 * x - 15.0) + 10.0);
    *dw = 30.0 * x * x * (x - 1.0) * (x - 1.0);
  }
}

// one residual term (donuts_mj.magnetics.law._tensor_scalar with the bases given)
static void table_residual(const sep_law_params* p, const double* cV, const double* cD, int i,
                           double dc, const double H[4], const double dH[4], int sh, const double* Nh,
                           const double* dNh, int sp, const double* Np, const double* dNp,
                           double ev[6]) {
  double nod[12];
  const int k_h = p->k_h, k_p = p->k_psi, nh = p->n_h, np_ = p->n_p;
  for (int z = 0; z < 12; z++) nod[z] = 0.0;
  for (int a = 0; a < 2; a++) {
    for (int q = 0; q < 2; q++) {
      int base = 6 * a + 3 * q;
      const double* coef = q == 0 ? cV : cD;
      for (int b = 0; b <= k_h; b++) {
        for (int g = 0; g <= k_p; g++) {
          double C = coef[((i + a) * nh + (sh - k_h + b)) * np_ + (sp - k_p + g)];
          nod[base] += C * Nh[b] * Np[g];
          nod[base + 1] += C * dNh[b] * Np[g];
          nod[base + 2] += C * Nh[b] * dNp[g];
        }
      }
    }
  }
  for (int m = 0; m < 3; m++) {
    double v = H[0] * nod[m] + H[1] * dc * nod[3 + m] + H[2] * nod[6 + m] + H[3] * dc * nod[9 + m];
    double vc = (dH[0] * nod[m] + dH[1] * dc * nod[3 + m] + dH[2] * nod[6 + m] +
                 dH[3] * dc * nod[9 + m]) / dc;
    if (m == 0) {
      ev[0] = v;
      ev[1] = vc;
    } else if (m == 1) {
      ev[2] = v;
      ev[4] = vc;
    } else {
      ev[3] = v;
      ev[5] = vc;
    }
  }
}

// one pair (donuts_mj.magnets._numba.table_pair): positions m, unit normals, strength-scaled
// levels; out = F_a (x, y), F_b (x, y), tau_a, tau_b (about the face points)
static void table_pair(const sep_law_params* p, double pax, double pay, double nax, double nay,
                       double la, double pbx, double pby, double nbx, double nby, double lb,
                       double out[6]) {
  const double mu0 = 4e-7 * M_PI;
  const double k = mu0 / (4.0 * M_PI);
  const double J2 = p->J * p->J;
  const double a2 = p->soft * p->soft * 1e-6;
  const double q_Am = p->q;
  double cax = pax - p->cd * 1e-3 * nax, cay = pay - p->cd * 1e-3 * nay;
  double cbx = pbx - p->cd * 1e-3 * nbx, cby = pby - p->cd * 1e-3 * nby;
  double half = 0.5 * p->lp * 1e-3;
  double dax, day, daz, dbx, dby, dbz;
  if (p->axis == 0) {
    dax = nax; day = nay; daz = 0.0;
    dbx = nbx; dby = nby; dbz = 0.0;
  } else {
    dax = 0.0; day = 0.0; daz = 1.0;
    dbx = 0.0; dby = 0.0; dbz = 1.0;
  }
  double r[12];  // charges: a north, a south, b north, b south (x, y, z)
  r[0] = cax + half * dax; r[1] = cay + half * day; r[2] = 0.0 + half * daz;
  r[3] = cax - half * dax; r[4] = cay - half * day; r[5] = 0.0 - half * daz;
  r[6] = cbx + half * dbx; r[7] = cby + half * dby; r[8] = 0.0 + half * dbz;
  r[9] = cbx - half * dbx; r[10] = cby - half * dby; r[11] = 0.0 - half * dbz;
  double fbx = 0.0, fby = 0.0, tau_a = 0.0, tau_b = 0.0;
  for (int i = 0; i < 2; i++) {
    double si = i == 0 ? 1.0 : -1.0;
    for (int j = 0; j < 2; j++) {
      double sj = j == 0 ? 1.0 : -1.0;
      double dx = r[6 + 3 * j] - r[3 * i];
      double dy = r[7 + 3 * j] - r[3 * i + 1];
      double dz = r[8 + 3 * j] - r[3 * i + 2];
      double D2 = dx * dx + dy * dy + dz * dz + a2;
      double D = sqrt(D2);
      double qq = si * sj * q_Am * q_Am * la * lb * J2;
      double f = k * qq / (D2 * D);
      double fx = f * dx, fy = f * dy;
      fbx += fx;
      fby += fy;
      tau_b += (r[6 + 3 * j] - pbx) * fy - (r[7 + 3 * j] - pby) * fx;
      tau_a -= (r[3 * i] - pax) * fy - (r[3 * i + 1] - pay) * fx;
    }
  }
  // induced terms
  for (int pass = 0; pass < 2; pass++) {
    int src;
    double lsrc, Cx, Cy, nx, ny, px, py, spx, spy;
    if (pass == 0) {
      src = 0; lsrc = la; Cx = cbx; Cy = cby; nx = nbx; ny = nby; px = pbx; py = pby; spx = pax; spy = pay;
    } else {
      src = 6; lsrc = lb; Cx = cax; Cy = cay; nx = nax; ny = nay; px = pax; py = pay; spx = pbx; spy = pby;
    }
    double H[3] = {0.0, 0.0, 0.0}, G[2][3][3], d[3], AH[3] = {0.0, 0.0, 0.0};
    for (int i = 0; i < 2; i++) {
      double si = i == 0 ? 1.0 : -1.0;
      d[0] = Cx - r[src + 3 * i];
      d[1] = Cy - r[src + 3 * i + 1];
      d[2] = 0.0 - r[src + 3 * i + 2];
      double D2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + a2;
      double D = sqrt(D2);
      double qi = si * q_Am * lsrc * p->J / (4.0 * M_PI);
      for (int a = 0; a < 3; a++) {
        H[a] += qi / (D2 * D) * d[a];
        for (int b = 0; b < 3; b++) {
          G[i][a][b] = qi / (D2 * D) * ((a == b ? 1.0 : 0.0) - 3.0 * d[a] * d[b] / D2);
        }
      }
    }
    const double R[3][3] = {{nx, -ny, 0.0}, {ny, nx, 0.0}, {0.0, 0.0, 1.0}};
    for (int a = 0; a < 3; a++) {
      for (int b = 0; b < 3; b++) {
        double Ars = 0.0;
        for (int c = 0; c < 3; c++) Ars += R[a][c] * p->alpha[c] * R[b][c];
        AH[a] += Ars * H[b];
      }
    }
    double Fd0 = 0.0, Fd1 = 0.0, tau_src = 0.0;
    for (int i = 0; i < 2; i++) {
      double Fi0 = 0.0, Fi1 = 0.0;
      for (int l = 0; l < 2; l++) {
        double acc = 0.0;
        for (int a = 0; a < 3; a++) acc += G[i][a][l] * AH[a];
        if (l == 0) {
          Fd0 += mu0 * acc;
          Fi0 = -mu0 * acc;
        } else {
          Fd1 += mu0 * acc;
          Fi1 = -mu0 * acc;
        }
      }
      tau_src += (r[src + 3 * i] - spx) * Fi1 - (r[src + 3 * i + 1] - spy) * Fi0;
    }
    double tau_d = mu0 * (AH[0] * H[1] - AH[1] * H[0]) + (Cx - px) * Fd1 - (Cy - py) * Fd0;
    if (pass == 0) {
      fbx += Fd0;
      fby += Fd1;
      tau_b += tau_d;
      tau_a += tau_src;
    } else {
      fbx -= Fd0;
      fby -= Fd1;
      tau_a += tau_d;
      tau_b += tau_src;
    }
  }
  // table part in relative coordinates (mm)
  double pa0 = pax * 1e3, pa1 = pay * 1e3, pb0 = pbx * 1e3, pb1 = pby * 1e3;
  double mx = nax - nbx, my = nay - nby;
  double norm = sqrt(mx * mx + my * my);
  if (norm > 1e-9) {
    mx /= norm;
    my /= norm;
    double tx = -my, ty = mx;
    double dx = pb0 - pa0, dy = pb1 - pa1;
    double s = dx * mx + dy * my;
    double h = dx * tx + dy * ty;
    double psi = atan2(nax * (-nby) - nay * (-nbx), nax * (-nbx) + nay * (-nby));
    double ws = p->width * sin(psi / 2);
    double root = sqrt(ws * ws + p->sref_a * p->sref_a);
    double c = s - root - p->sref_b;
    double ds_ref = ws * p->width * cos(psi / 2) / (2.0 * root);
    const double c_lo = p->blend[0], c_hi = p->blend[1], h_lo = p->blend[2], h_hi = p->blend[3];
    const double p_lo = p->blend[4], p_hi = p->blend[5];
    double wc, dwc, wh, dwh, wp, dwp;
    smooth5((c_hi - c) / (c_hi - c_lo), &wc, &dwc);
    smooth5((h_hi - fabs(h)) / (h_hi - h_lo), &wh, &dwh);
    smooth5((p_hi - fabs(psi)) / (p_hi - p_lo), &wp, &dwp);
    double w = wc * wh * wp;
    if (w > 0.0) {
      double cq = c > 0.0 ? c : 0.0;
      double ext = c - cq;
      const int n = p->n_c;
      const double* cn = p->c_nodes;
      double cc = cq;
      if (cc < cn[0]) cc = cn[0];
      if (cc > cn[n - 1]) cc = cn[n - 1];
      int ic = 0;
      while (ic < n - 2 && cn[ic + 1] <= cc) ic++;
      double dc = cn[ic + 1] - cn[ic];
      double t = (cc - cn[ic]) / dc;
      double t2 = t * t, t3 = t2 * t;
      double Hh[4] = {2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2};
      double dHh[4] = {6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t};
      double Nh[TABLE_MAXK + 1], dNh[TABLE_MAXK + 1], Np[TABLE_MAXK + 1], dNp[TABLE_MAXK + 1];
      double Nm[TABLE_MAXK + 1], dNm[TABLE_MAXK + 1], ev[6];
      int sh = bspline_basis(p->t_h, p->n_th, p->k_h, h, Nh, dNh);
      int sp = bspline_basis(p->t_psi, p->n_tp, p->k_psi, psi, Np, dNp);
      int sm = bspline_basis(p->t_psi, p->n_tp, p->k_psi, -psi, Nm, dNm);
      double G0 = 0.0, G1 = 0.0, G2 = 0.0, G3 = 0.0;
      for (int term = 0; term < 3; term++) {
        double sg, weight;
        if (term == 0) {
          table_residual(p, p->cross_V, p->cross_D, ic, dc, Hh, dHh, sh, Nh, dNh, sp, Np, dNp, ev);
          sg = 1.0;
          weight = la * lb;
        } else if (term == 1) {
          table_residual(p, p->self_V, p->self_D, ic, dc, Hh, dHh, sh, Nh, dNh, sp, Np, dNp, ev);
          sg = 1.0;
          weight = la * la;
        } else {
          table_residual(p, p->self_V, p->self_D, ic, dc, Hh, dHh, sh, Nh, dNh, sm, Nm, dNm, ev);
          sg = -1.0;
          weight = lb * lb;
        }
        G0 += weight * (ev[0] + ext * ev[1]);
        G1 += weight * ev[1];
        G2 += weight * (ev[2] + ext * ev[4]);
        G3 += weight * sg * (ev[3] + ext * ev[5]);
      }
      double sh_ = h > 0 ? 1.0 : (h < 0 ? -1.0 : 0.0);
      double sp_ = psi > 0 ? 1.0 : (psi < 0 ? -1.0 : 0.0);
      double dw_dc = -dwc / (c_hi - c_lo) * wh * wp;
      double dw_dh = -dwh / (h_hi - h_lo) * sh_ * wc * wp;
      double dw_dp = -dwp / (p_hi - p_lo) * sp_ * wc * wh;
      double Uc = J2 * (dw_dc * G0 + w * G1);
      double Uh = J2 * (dw_dh * G0 + w * G2);
      double Up = J2 * (dw_dp * G0 + w * G3) - Uc * ds_ref;
      double gx = -1e3 * (Uc * mx + Uh * tx);
      double gy = -1e3 * (Uc * my + Uh * ty);
      double tb_ = -(Uc * h / 2 - Uh * s / 2 + Up);
      fbx += gx;
      fby += gy;
      tau_b += tb_;
      tau_a += -tb_ - ((dx * 1e-3) * gy - (dy * 1e-3) * gx);
    }
  }
  out[0] = -fbx;
  out[1] = -fby;
  out[2] = fbx;
  out[3] = fby;
  out[4] = tau_a;
  out[5] = tau_b;
}

// the pair in its own frame: a's face point at the origin, b's at (dist, 0)
static void law_table_pair(const sep_law_params* p, const double ca[NCOEF], const double cb[NCOEF],
                           double dist, double inv_dist, double nau, double nav, double nbu,
                           double nbv, double out[4]) {
  (void)inv_dist;
  double o[6];
  table_pair(p, 0.0, 0.0, nau, nav, ca[0], dist, 0.0, nbu, nbv, cb[0], o);
  out[0] = o[2];
  out[1] = o[3];
  out[2] = o[4];
  out[3] = o[5];
}

static const sep_law kLaws[] = {
  {"dipole", law_dipole_setup, law_dipole_prepare, law_dipole_pair},
  {"table", law_table_setup, law_table_prepare, law_table_pair},
};
static const int kNumLaws = sizeof(kLaws) / sizeof(kLaws[0]);

//---------------------------------- per-instance data ---------------------------------------------

typedef struct {
  const sep_law* law;
  sep_law_params prm;
  int nmod, nsep, planar, stateadr;
  int* site;       // (nsep) site ids
  int* body;       // (nsep) body of each SEP's site
  int* act;        // (nsep) actuator holding each SEP's level
  int* group;      // (nsep) interaction group
  int* fixed;      // (nsep) 1: the SEP's body has no dof in its chain (forces there move nothing)
  int* chain_adr;  // (nbody + 1) dof chain of every body: dofs chain[chain_adr[b] .. chain_adr[b+1])
  int* chain;
  int nbody;
  // scratch, rewritten by every compute (never carried from one step to the next, so that
  // simulations sharing an mjData in a non-persistent mujoco.batch cannot see each other)
  double* level;   // (nsep)
  double* coef;    // (nsep * NCOEF)
  double* dip;     // (nsep * 2) dipole points
  double* nrm;     // (nsep * 2) unit normals
  double* frc;     // (nsep * 3) force x, y and torque about the dipole point
  int* used;       // (nsep) SEP took part in a pair this step
  double* mod;     // (nmod * 3) bounding circle of each module's dipole points: x, y, radius
  int* mod_on;     // (nmod) module has an SEP that is on
  double* bwrench; // (nbody * 6) wrench at each body's COM: force, torque
  int* bused;      // (nbody)
  int* blist;      // (nbody) bodies with a wrench this step
  // neighbour list (a cache: checked against the current dipole points and levels at every step,
  // so that a list made for another simulation on the same mjData is rebuilt, never misused)
  int have_list, npair, cap;
  int* pa;         // (npair) pair members, in build order
  int* pb;
  double* dip0;    // (nsep * 2) dipole points at the last build
  unsigned char* on0;  // (nsep) on/off pattern at the last build
} sep_data;

static void sep_free(sep_data* s) {
  if (!s) return;
  free(s->site); free(s->body); free(s->act); free(s->group); free(s->fixed);
  free(s->chain_adr); free(s->chain);
  free(s->level); free(s->coef); free(s->dip); free(s->nrm); free(s->frc); free(s->used);
  free(s->mod); free(s->mod_on); free(s->bwrench); free(s->bused); free(s->blist);
  free(s->pa); free(s->pb); free(s->dip0); free(s->on0);
  free(s->prm.tdata);
  free(s);
}

static int read_double(const mjModel* m, int instance, int attr, double* out) {
  const char* txt = mj_getPluginConfig(m, instance, kAttributes[attr]);
  char* end = NULL;
  if (!txt || !*txt) {
    mju_warning("%s: config attribute '%s' is required", PLUGIN_NAME, kAttributes[attr]);
    return -1;
  }
  *out = strtod(txt, &end);
  while (end && (*end == ' ' || *end == '\t')) end++;
  if (!end || *end || !isfinite(*out)) {
    mju_warning("%s: config attribute '%s' = '%s' is not a finite number", PLUGIN_NAME,
                kAttributes[attr], txt);
    return -1;
  }
  return 0;
}

// everything derived from the model and the config; NULL (after mju_warning) on a bad model
static sep_data* sep_make(const mjModel* m, int instance) {
  sep_data* s = (sep_data*)calloc(1, sizeof(sep_data));
  if (!s) return NULL;
  double nmod_d;
  sep_law_params* p = &s->prm;
  if (read_double(m, instance, ATTR_MODULES, &nmod_d) ||
      read_double(m, instance, ATTR_PULL, &p->pull_N) ||
      read_double(m, instance, ATTR_FALLOFF, &p->falloff_m) ||
      read_double(m, instance, ATTR_FERROUS, &p->ferrous) ||
      read_double(m, instance, ATTR_CAPSOFT, &p->cap_soft) ||
      read_double(m, instance, ATTR_CUTOFF, &p->cutoff_m) ||
      read_double(m, instance, ATTR_CLAMP, &p->clamp) ||
      read_double(m, instance, ATTR_SKIN, &p->skin_m)) {
    sep_free(s);
    return NULL;
  }
  if (nmod_d < 1 || nmod_d != floor(nmod_d) || nmod_d > 9999) {
    mju_warning("%s: 'modules' must be a whole number >= 1, got %g", PLUGIN_NAME, nmod_d);
    sep_free(s);
    return NULL;
  }
  if (!(p->pull_N > 0 && p->falloff_m > 0 && p->cutoff_m > 2 * p->falloff_m && p->clamp >= 0 &&
        p->skin_m > 0)) {
    mju_warning("%s: need pull_at_contact_N > 0, falloff_m > 0, cutoff_m > 2 falloff_m, "
                "clamp_fraction >= 0 and skin_m > 0", PLUGIN_NAME);
    sep_free(s);
    return NULL;
  }
  const char* lawname = mj_getPluginConfig(m, instance, kAttributes[ATTR_LAW]);
  if (!lawname || !*lawname) lawname = "dipole";
  for (int k = 0; k < kNumLaws; k++) {
    if (!strcmp(kLaws[k].name, lawname)) s->law = &kLaws[k];
  }
  if (!s->law) {
    mju_warning("%s: unknown force law '%s'", PLUGIN_NAME, lawname);
    sep_free(s);
    return NULL;
  }
  // derived constants: the expressions of donuts_mj.sep (SEPParams, SEPForceField)
  double mu0 = 4e-7 * M_PI;
  double r = 2.0 * p->falloff_m;
  p->d0 = p->falloff_m;
  p->m0 = sqrt(p->pull_N * 2.0 * M_PI * pow(r, 4.0) / (3.0 * mu0));
  p->k_soft = p->ferrous * 2.0 * M_PI * pow(2.0 * p->falloff_m, 3.0) / mu0;
  p->k1 = mu0 / (4.0 * M_PI);
  p->k3 = 3.0 * mu0 / (4.0 * M_PI);
  p->rmin = p->clamp * 2.0 * p->falloff_m;
  p->inv_rmin = 1.0 / p->rmin;
  if (s->law->setup(p, m, instance)) {
    sep_free(s);
    return NULL;
  }

  int nmod = (int)nmod_d, nsep = NSEG * (int)nmod_d, nbody = (int)m->nbody;
  s->nmod = nmod;
  s->nsep = nsep;
  s->nbody = nbody;
  s->stateadr = m->plugin_stateadr[instance];
  s->site = (int*)calloc(nsep, sizeof(int));
  s->body = (int*)calloc(nsep, sizeof(int));
  s->act = (int*)calloc(nsep, sizeof(int));
  s->group = (int*)calloc(nsep, sizeof(int));
  s->fixed = (int*)calloc(nsep, sizeof(int));
  s->chain_adr = (int*)calloc(nbody + 1, sizeof(int));
  s->level = (double*)calloc(nsep, sizeof(double));
  s->coef = (double*)calloc((size_t)nsep * NCOEF, sizeof(double));
  s->dip = (double*)calloc((size_t)nsep * 2, sizeof(double));
  s->nrm = (double*)calloc((size_t)nsep * 2, sizeof(double));
  s->frc = (double*)calloc((size_t)nsep * 3, sizeof(double));
  s->used = (int*)calloc(nsep, sizeof(int));
  s->mod = (double*)calloc((size_t)nmod * 3, sizeof(double));
  s->mod_on = (int*)calloc(nmod, sizeof(int));
  s->bwrench = (double*)calloc((size_t)nbody * 6, sizeof(double));
  s->bused = (int*)calloc(nbody, sizeof(int));
  s->blist = (int*)calloc(nbody, sizeof(int));
  s->dip0 = (double*)calloc((size_t)nsep * 2, sizeof(double));
  s->on0 = (unsigned char*)calloc(nsep, 1);
  if (!s->dip0 || !s->on0 || !s->site || !s->body || !s->act || !s->group || !s->fixed || !s->chain_adr || !s->level ||
      !s->coef || !s->dip || !s->nrm || !s->frc || !s->used || !s->mod || !s->mod_on ||
      !s->bwrench || !s->bused || !s->blist) {
    mju_warning("%s: out of memory", PLUGIN_NAME);
    sep_free(s);
    return NULL;
  }
  char name[64];
  for (int i = 0; i < nmod; i++) {
    for (int k = 0; k < NSEG; k++) {
      int a = NSEG * i + k;
      snprintf(name, sizeof(name), "m%02d_sep_%02d", i, k);
      s->site[a] = mj_name2id(m, mjOBJ_SITE, name);
      s->act[a] = mj_name2id(m, mjOBJ_ACTUATOR, name);
      if (s->site[a] < 0 || s->act[a] < 0) {
        mju_warning("%s: the model has no %s named '%s' (modules = %d)", PLUGIN_NAME,
                    s->site[a] < 0 ? "site" : "actuator", name, nmod);
        sep_free(s);
        return NULL;
      }
      s->body[a] = m->site_bodyid[s->site[a]];
      s->fixed[a] = m->body_weldid[s->body[a]] == 0;
      s->group[a] = i;
    }
  }
  const char* groups = mj_getPluginConfig(m, instance, kAttributes[ATTR_GROUPS]);
  if (groups && *groups) {
    const char* c = groups;
    for (int a = 0; a < nsep; a++) {
      char* end = NULL;
      long g = strtol(c, &end, 10);
      if (end == c) {
        mju_warning("%s: 'groups' must give one integer per SEP (%d)", PLUGIN_NAME, nsep);
        sep_free(s);
        return NULL;
      }
      s->group[a] = (int)g;
      c = end;
    }
    while (*c == ' ' || *c == '\t') c++;
    if (*c) {
      mju_warning("%s: 'groups' has more than one integer per SEP (%d)", PLUGIN_NAME, nsep);
      sep_free(s);
      return NULL;
    }
  }
  // planar model: only slides and hinges about z (the test of Simulation.__init__)
  s->planar = 1;
  for (int j = 0; j < m->njnt; j++) {
    int t = m->jnt_type[j];
    int zaxis = fabs(m->jnt_axis[3 * j]) < 1e-12 && fabs(m->jnt_axis[3 * j + 1]) < 1e-12;
    if (!(t == mjJNT_SLIDE || (t == mjJNT_HINGE && zaxis))) s->planar = 0;
  }
  // dof chain of every body, in mj_jac's order (from the body's last dof to the root)
  int total = 0;
  for (int b = 0; b < nbody; b++) {
    s->chain_adr[b] = total;
    int k = b;
    while (k > 0 && m->body_dofnum[k] == 0) k = m->body_parentid[k];
    if (k > 0) {
      for (int i = m->body_dofadr[k] + m->body_dofnum[k] - 1; i >= 0; i = m->dof_parentid[i]) total++;
    }
  }
  s->chain_adr[nbody] = total;
  s->chain = (int*)calloc(total > 0 ? total : 1, sizeof(int));
  if (!s->chain) {
    mju_warning("%s: out of memory", PLUGIN_NAME);
    sep_free(s);
    return NULL;
  }
  for (int b = 0; b < nbody; b++) {
    int n = s->chain_adr[b];
    int k = b;
    while (k > 0 && m->body_dofnum[k] == 0) k = m->body_parentid[k];
    if (k > 0) {
      for (int i = m->body_dofadr[k] + m->body_dofnum[k] - 1; i >= 0; i = m->dof_parentid[i]) {
        s->chain[n++] = i;
      }
    }
  }
  return s;
}

//---------------------------------- plugin callbacks ----------------------------------------------

static int sep_nstate(const mjModel* m, int instance) {
  const char* txt = mj_getPluginConfig(m, instance, kAttributes[ATTR_MODULES]);
  long n = txt ? strtol(txt, NULL, 10) : 0;
  return n > 0 ? (int)(NSEG * n) : 0;
}

static int sep_init(const mjModel* m, mjData* d, int instance) {
  sep_data* s = sep_make(m, instance);
  if (!s) return -1;
  d->plugin_data[instance] = (uintptr_t)s;
  return 0;
}

static void sep_destroy(mjData* d, int instance) {
  sep_free((sep_data*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void sep_copy(mjData* dest, const mjModel* m, const mjData* src, int instance) {
  (void)src;
  dest->plugin_data[instance] = (uintptr_t)sep_make(m, instance);
}

static void sep_reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {
  (void)plugin_data;
  int n = m->plugin_statenum[instance];
  for (int k = 0; k < n; k++) plugin_state[k] = 1.0;  // pull factor 1: the configured pull
}

// force and torque at the body's COM -> qfrc, along the body's dof chain (mj_applyFT, sparse)
static void apply_ft(const mjModel* m, const mjData* d, const sep_data* s, int b, const double w[6],
                     mjtNum* qfrc) {
  const mjtNum* com = d->xipos + 3 * b;
  const mjtNum* root = d->subtree_com + 3 * m->body_rootid[b];
  double ox = com[0] - root[0], oy = com[1] - root[1], oz = com[2] - root[2];
  for (int n = s->chain_adr[b]; n < s->chain_adr[b + 1]; n++) {
    int i = s->chain[n];
    const mjtNum* c = d->cdof + 6 * i;  // rotation (3), translation (3)
    // jacp = c_lin + c_rot x offset, jacr = c_rot
    double jx = c[3] + (c[1] * oz - c[2] * oy);
    double jy = c[4] + (c[2] * ox - c[0] * oz);
    double jz = c[5] + (c[0] * oy - c[1] * ox);
    qfrc[i] += (jx * w[0] + jy * w[1] + jz * w[2]) + (c[0] * w[3] + c[1] * w[4] + c[2] * w[5]);
  }
}

// The neighbour list: every pair (a, b) of SEPs of two modules I < J, of different groups, not
// both off, not both on bodies without dofs, whose dipole points lie within cutoff + skin; in
// the order of the loops (I, J, SEP of I, SEP of J). Culled by each module's bounding circle.
// Returns 0, or -1 when out of memory.
static int build_list(sep_data* s) {
  const sep_law_params* p = &s->prm;
  const int nmod = s->nmod;
  for (int i = 0; i < nmod; i++) {
    double cx = 0, cy = 0;
    for (int k = 0; k < NSEG; k++) {
      cx += s->dip[2 * (NSEG * i + k)];
      cy += s->dip[2 * (NSEG * i + k) + 1];
    }
    cx /= NSEG;
    cy /= NSEG;
    double rad2 = 0;
    for (int k = 0; k < NSEG; k++) {
      double dx = s->dip[2 * (NSEG * i + k)] - cx, dy = s->dip[2 * (NSEG * i + k) + 1] - cy;
      double q = dx * dx + dy * dy;
      if (q > rad2) rad2 = q;
    }
    s->mod[3 * i] = cx;
    s->mod[3 * i + 1] = cy;
    s->mod[3 * i + 2] = sqrt(rad2);
  }
  const double reach = p->cutoff_m + p->skin_m;
  const double reach2 = reach * reach;
  int n = 0;
  for (int I = 0; I < nmod; I++) {
    for (int J = I + 1; J < nmod; J++) {
      if (!s->mod_on[I] && !s->mod_on[J]) continue;
      double dx = s->mod[3 * J] - s->mod[3 * I], dy = s->mod[3 * J + 1] - s->mod[3 * I + 1];
      double rij = (s->mod[3 * I + 2] + s->mod[3 * J + 2] + reach) * (1.0 + 1e-9);
      if (dx * dx + dy * dy > rij * rij) continue;
      const double cjx = s->mod[3 * J], cjy = s->mod[3 * J + 1];
      double rj = (s->mod[3 * J + 2] + reach) * (1.0 + 1e-9);
      rj *= rj;
      for (int ka = 0; ka < NSEG; ka++) {
        int a = NSEG * I + ka;
        if (s->level[a] == 0.0 && !s->mod_on[J]) continue;  // off-off pairs do not interact
        double ax = s->dip[2 * a], ay = s->dip[2 * a + 1];
        double qx = cjx - ax, qy = cjy - ay;
        if (qx * qx + qy * qy > rj) continue;  // no SEP of J within reach of a
        for (int kb = 0; kb < NSEG; kb++) {
          int b = NSEG * J + kb;
          if (s->level[a] == 0.0 && s->level[b] == 0.0) continue;
          if (s->group[a] == s->group[b] || (s->fixed[a] && s->fixed[b])) continue;
          double rx = s->dip[2 * b] - ax, ry = s->dip[2 * b + 1] - ay;
          if (rx * rx + ry * ry >= reach2) continue;
          if (n == s->cap) {
            int cap = s->cap ? 2 * s->cap : 1024;
            int* pa = (int*)realloc(s->pa, sizeof(int) * cap);
            if (pa) s->pa = pa;
            int* pb = (int*)realloc(s->pb, sizeof(int) * cap);
            if (pb) s->pb = pb;
            if (!pa || !pb) {
              mju_warning("%s: out of memory for the neighbour list", PLUGIN_NAME);
              s->have_list = 0;
              s->npair = 0;
              return -1;
            }
            s->cap = cap;
          }
          s->pa[n] = a;
          s->pb[n] = b;
          n++;
        }
      }
    }
  }
  s->npair = n;
  for (int a = 0; a < s->nsep; a++) {
    s->dip0[2 * a] = s->dip[2 * a];
    s->dip0[2 * a + 1] = s->dip[2 * a + 1];
    s->on0[a] = s->level[a] != 0.0;
  }
  s->have_list = 1;
  return 0;
}

static void sep_compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  if (!(capability_bit & mjPLUGIN_PASSIVE)) return;
  sep_data* s = (sep_data*)d->plugin_data[instance];
  if (!s) return;
  const sep_law* law = s->law;
  const sep_law_params* p = &s->prm;
  const int nsep = s->nsep, nmod = s->nmod;
  const mjtNum* pull = d->plugin_state + s->stateadr;

  // levels (actuator controls, clamped as ctrlrange would) and per-SEP law coefficients
  int any = 0;
  for (int i = 0; i < nmod; i++) s->mod_on[i] = 0;
  for (int a = 0; a < nsep; a++) {
    double l = d->ctrl[s->act[a]];
    l = l > 1.0 ? 1.0 : (l < -1.0 ? -1.0 : l);
    s->level[a] = l;
    if (l != 0.0) {
      any = 1;
      s->mod_on[a / NSEG] = 1;
    }
  }
  if (!any) return;  // every SEP off: no pair interacts (off-off pairs do not)
  for (int a = 0; a < nsep; a++) law->prepare(p, s->level[a], pull[a], s->coef + NCOEF * a);

  // dipole points and normals (the site x axis)
  const double d0 = p->d0;
  for (int a = 0; a < nsep; a++) {
    const mjtNum* x = d->site_xpos + 3 * s->site[a];
    const mjtNum* r = d->site_xmat + 9 * s->site[a];
    s->nrm[2 * a] = r[0];
    s->nrm[2 * a + 1] = r[3];
    s->dip[2 * a] = x[0] - d0 * r[0];
    s->dip[2 * a + 1] = x[1] - d0 * r[3];
  }

  // the neighbour list: rebuilt when the on/off pattern changed or a dipole point moved more than
  // half the skin since the last build (then no pair can have come within the cutoff unseen)
  int rebuild = !s->have_list;
  const double half2 = 0.25 * p->skin_m * p->skin_m;
  for (int a = 0; a < nsep && !rebuild; a++) {
    double dx = s->dip[2 * a] - s->dip0[2 * a], dy = s->dip[2 * a + 1] - s->dip0[2 * a + 1];
    if (dx * dx + dy * dy > half2 || (s->level[a] != 0.0) != s->on0[a]) rebuild = 1;
  }
  if (rebuild && build_list(s)) return;  // (out of memory: warned, no magnet forces this step)

  // every listed pair within the cutoff, in the list's order: the order of the loops of
  // build_list, whatever the step the list was built at, so the sums do not depend on it
  memset(s->frc, 0, sizeof(double) * 3 * nsep);
  memset(s->used, 0, sizeof(int) * nsep);
  const double cutoff = p->cutoff_m, rmin = p->rmin;
  const double far2 = cutoff * cutoff * (1.0 + 1e-9);
  double out[4];
  for (int q = 0; q < s->npair; q++) {
    int a = s->pa[q], b = s->pb[q];
    double rx = s->dip[2 * b] - s->dip[2 * a];
    double ry = s->dip[2 * b + 1] - s->dip[2 * a + 1];
    double r2 = rx * rx + ry * ry;
    if (r2 > far2) continue;  // surely beyond the cutoff (by more than rounding)
    double dist = sqrt(r2);
    if (!(dist < cutoff)) continue;
    double sc = 1.0 / (dist > 1e-300 ? dist : 1e-300);
    double ux = rx * sc, uy = ry * sc;
    const double* na = s->nrm + 2 * a;
    const double* nb = s->nrm + 2 * b;
    law->pair(p, s->coef + NCOEF * a, s->coef + NCOEF * b, dist, sc,
              na[0] * ux + na[1] * uy, na[1] * ux - na[0] * uy,
              nb[0] * ux + nb[1] * uy, nb[1] * ux - nb[0] * uy, out);
    double ta = out[2], tb = out[3];
    if (dist < rmin) {  // clamped pair: balance the torques against the true lever arm
      double resid = (ta + tb + dist * out[1]) * 0.5;
      ta -= resid;
      tb -= resid;
    }
    double fx = out[0] * ux - out[1] * uy;
    double fy = out[0] * uy + out[1] * ux;
    s->frc[3 * a] -= fx;
    s->frc[3 * a + 1] -= fy;
    s->frc[3 * a + 2] += ta;
    s->frc[3 * b] += fx;
    s->frc[3 * b + 1] += fy;
    s->frc[3 * b + 2] += tb;
    s->used[a] = s->used[b] = 1;
  }

  // wrench of every SEP at its body's COM (Simulation._apply_sep_forces), summed per body
  int nb = 0;
  for (int a = 0; a < nsep; a++) {
    if (!s->used[a]) continue;
    int b = s->body[a];
    if (!s->bused[b]) {
      s->bused[b] = 1;
      s->blist[nb++] = b;
      memset(s->bwrench + 6 * b, 0, 6 * sizeof(double));
    }
    const mjtNum* com = d->xipos + 3 * b;
    double fx = s->frc[3 * a], fy = s->frc[3 * a + 1];
    double ax = s->dip[2 * a] - com[0], ay = s->dip[2 * a + 1] - com[1];
    double* w = s->bwrench + 6 * b;
    w[0] += fx;
    w[1] += fy;
    w[5] += ax * fy - ay * fx + s->frc[3 * a + 2];
    if (!s->planar) {  // x/y torques of the in-plane force about a COM off the SEP plane
      double az = d->site_xpos[3 * s->site[a] + 2] - com[2];
      w[3] += -az * fy;
      w[4] += az * fx;
    }
  }
  for (int n = 0; n < nb; n++) {
    int b = s->blist[n];
    apply_ft(m, d, s, b, s->bwrench + 6 * b, d->qfrc_passive);
    s->bused[b] = 0;
  }
}

//---------------------------------- exports -------------------------------------------------------

// Step d up to nstep times with the guard of donuts_mj.sim.Simulation after every step (no Python
// in the loop). Before step k, if levels is not NULL, ctrl[act[j]] = levels[k * nact + j]. After
// each step: every |qvel[i]| <= qvel_max[i] (NaN fails), qpos finite, and no warning counter
// fatal[i] above seen[i]. Returns the number of steps taken; *failed_t0 is the start time of the
// step that failed the guard (the last one taken), or NaN if none failed.
int donuts_step_guarded(const mjModel* m, mjData* d, int nstep, const int* act, int nact,
                        const mjtNum* levels, const mjtNum* qvel_max, const int* fatal, int nfatal,
                        const int* seen, double* failed_t0) {
  *failed_t0 = NAN;
  for (int k = 0; k < nstep; k++) {
    if (levels) {
      const mjtNum* row = levels + (size_t)k * nact;
      for (int j = 0; j < nact; j++) d->ctrl[act[j]] = row[j];
    }
    double t0 = d->time;
    mj_step(m, d);
    int ok = 1;
    for (int i = 0; i < m->nv && ok; i++) {
      if (!(fabs(d->qvel[i]) <= qvel_max[i])) ok = 0;
    }
    for (int i = 0; i < m->nq && ok; i++) {
      if (!isfinite(d->qpos[i])) ok = 0;
    }
    for (int i = 0; i < nfatal && ok; i++) {
      if (d->warning[fatal[i]].number > seen[i]) ok = 0;
    }
    if (!ok) {
      *failed_t0 = t0;
      return k + 1;
    }
  }
  return nstep;
}

// MuJoCo header version this library was compiled against (the loader compares it with mj_version)
int donuts_sep_header_version(void) { return mjVERSION_HEADER; }

// wall clock in milliseconds, for mjcb_time (MuJoCo's profiler; installed through ctypes)
mjtNum donuts_timer_ms(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return 1e3 * (mjtNum)t.tv_sec + 1e-6 * (mjtNum)t.tv_nsec;
}

mjPLUGIN_LIB_INIT(donuts_sep) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = PLUGIN_NAME;
  plugin.capabilityflags = mjPLUGIN_PASSIVE;
  plugin.nattribute = NATTR;
  plugin.attributes = kAttributes;
  plugin.nstate = sep_nstate;
  plugin.init = sep_init;
  plugin.destroy = sep_destroy;
  plugin.copy = sep_copy;
  plugin.reset = sep_reset;
  plugin.compute = sep_compute;
  mjp_registerPlugin(&plugin);
}
