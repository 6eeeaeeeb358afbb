// The one translation unit that instantiates Pinocchio's algorithms (see robot_terms.hpp).
#include "dvrk/robot_terms.hpp"

#include <Eigen/QR>
#include <cmath>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>
#include <stdexcept>

namespace dvrk {

namespace pin = pinocchio;

namespace {
constexpr double kPredictStep = 0.01;     // loops.PREDICT_STEP [rad or m]
constexpr double kSolveStep = 0.1;        // largest actuated change per Newton stage
constexpr int kNewtonIterations = 30;
constexpr double kNewtonTolerance = 1e-13;  // [m]
constexpr double kClosedTolerance = 1e-9;   // [m]
const auto LWA = pin::LOCAL_WORLD_ALIGNED;

struct Nonzero {
  int row, col;
  double value;
};

// One product term of P^T M P's upper half: M_a(j, k) += w M(i, l), i <= l, w = P_ij P_lk.
struct CoupledEntry {
  int j, k, i, l;
  double w;
};

// The products with the constant coupling P, over its nonzeros. Eigen's sparse-dense products
// walked its compressed storage through iterators for every one of them (callgrind: most of
// compute_terms' own instructions); these are the multiply-adds and nothing else.
// y <- y + P x
void coupling_times(const std::vector<Nonzero>& P, const VecIn& x, Vec& y) {
  for (const Nonzero& e : P) y[e.row] += e.value * x[e.col];
}

// Y <- X P, X (rows, nq_full), Y (rows, n) zeroed by the caller (columns of a few rows: no
// dynamic-size block expression around each).
void times_coupling(const std::vector<Nonzero>& P, const Mat& X, Mat& Y) {
  const Eigen::Index rows = X.rows();
  for (const Nonzero& e : P) {
    const double* x = X.data() + e.row * rows;
    double* y = Y.data() + e.col * rows;
    for (Eigen::Index r = 0; r < rows; ++r) y[r] += e.value * x[r];
  }
}

// y <- P^T x, y zeroed by the caller.
void coupling_transpose_times(const std::vector<Nonzero>& P, const Vec& x, Vec& y) {
  for (const Nonzero& e : P) y[e.col] += e.value * x[e.row];
}

pin::SE3 se3(const Mat4& T) { return pin::SE3(T.topLeftCorner<3, 3>(), T.topRightCorner<3, 1>()); }
}  // namespace

struct RobotModelImpl {
  pin::Model model;
  Coupling coupling = Coupling::serial;
  pin::FrameIndex ee = 0;
  std::vector<std::pair<pin::FrameIndex, pin::FrameIndex>> loops;
  Eigen::VectorXi ia, ip;
  Mat P;
  // P's nonzeros by column (a parallelogram adds a few to a selection: 13 for the MTM's 9x7)
  std::vector<Nonzero> P_nz;
  std::vector<CoupledEntry> PtMP;  // P^T M P over pairs of them, from M's upper half
  Vec c, spring_k, spring_q_eq, q_full_start;
  std::vector<Vec3> axis;       // per joint (0: the universe), as the joint model has it
  std::vector<bool> prismatic;  // per joint: prismatic, else revolute
  bool springs = false;
  int n = 0;
};

struct RobotDataImpl {
  explicit RobotDataImpl(const RobotModelImpl& m)
      : data(m.model),
        cod(3 * static_cast<int>(m.loops.size()), static_cast<int>(m.ip.size())),
        last_full(m.q_full_start),
        S(m.coupling == Coupling::affine ? m.P : Mat::Zero(m.model.nv, m.n)),
        Jc(3 * m.loops.size(), m.model.nv),
        r(3 * m.loops.size()),
        Jframe(6, m.model.nv),
        MS(m.model.nv, m.n),
        v_full(Vec::Zero(m.model.nv)),
        bias(Vec::Zero(m.model.nv)),
        zero(Vec::Zero(m.model.nv)),
        h_full(m.model.nv) {}
  pin::Data data;
  Eigen::CompleteOrthogonalDecomposition<Mat> cod;
  Vec last_full;
  Mat S;             // v_full = S v
  bool has_S = false;  // S is the map at last_full (solved loops)
  Mat Jc;            // constraint Jacobian at the last solve
  Vec r;             // loop residuals at the last solve
  Mat Jp_pinv;
  Mat Jframe;
  Mat MS;  // M_full S
  Vec v_full, bias, zero, h_full;
};

RobotModel make_robot_model(const RobotSpec& spec) {
  auto impl = std::make_shared<RobotModelImpl>();
  pin::Model& model = impl->model;
  model.name = spec.name;
  model.gravity = pin::Motion(spec.gravity, Vec3::Zero());
  impl->axis.assign(1, Vec3::Zero());
  impl->prismatic.assign(1, false);
  for (const JointSpec& j : spec.joints) {
    impl->axis.push_back(j.axis);
    impl->prismatic.push_back(j.prismatic);
    pin::JointIndex id;
    if (j.prismatic) {
      id = model.addJoint(j.parent, pin::JointModelPrismaticUnaligned(j.axis), se3(j.placement), j.name);
    } else {
      id = model.addJoint(j.parent, pin::JointModelRevoluteUnaligned(j.axis), se3(j.placement), j.name);
    }
    if (j.mass > 0.0) {
      model.appendBodyToJoint(id, pin::Inertia(j.mass, j.com, j.inertia), pin::SE3::Identity());
    }
  }
  if (spec.armature.size() != model.nv) {
    throw std::invalid_argument("armature: expected one value per tree joint");
  }
  model.armature = spec.armature;
  auto add_frame = [&](const std::string& name, const FrameSpec& f) {
    return model.addFrame(pin::Frame(name, static_cast<pin::JointIndex>(f.joint), se3(f.placement),
                                     pin::OP_FRAME));
  };
  impl->ee = add_frame("ee", spec.ee);
  for (std::size_t k = 0; k < spec.loop_frames.size(); ++k) {
    impl->loops.emplace_back(add_frame("loop" + std::to_string(k) + "_a", spec.loop_frames[k].first),
                             add_frame("loop" + std::to_string(k) + "_b", spec.loop_frames[k].second));
  }
  impl->coupling = spec.coupling;
  impl->n = static_cast<int>(spec.effort_limits.size());
  if (spec.coupling == Coupling::serial) {
    if (model.nq != impl->n) throw std::invalid_argument("serial robot: nq_full != n");
    impl->ia = Eigen::VectorXi::LinSpaced(impl->n, 0, impl->n - 1);
  } else {
    impl->ia = spec.ia;
    impl->ip = spec.ip;
  }
  impl->P = spec.P;
  for (int j = 0; j < spec.P.cols(); ++j) {
    for (int i = 0; i < spec.P.rows(); ++i) {
      if (spec.P(i, j) != 0.0) impl->P_nz.push_back({i, j, spec.P(i, j)});  // however small
    }
  }
  for (const Nonzero& a : impl->P_nz) {
    for (const Nonzero& b : impl->P_nz) {
      if (a.col <= b.col) {
        impl->PtMP.push_back({a.col, b.col, std::min(a.row, b.row), std::max(a.row, b.row),
                              a.value * b.value});
      }
    }
  }
  impl->c = spec.c;
  impl->spring_k = spec.spring_k.size() ? spec.spring_k : Vec::Zero(model.nq);
  impl->spring_q_eq = spec.spring_q_eq.size() ? spec.spring_q_eq : Vec::Zero(model.nq);
  impl->springs = (impl->spring_k.array() > 0.0).any();
  impl->q_full_start = spec.q_full_start.size() ? spec.q_full_start : Vec::Zero(model.nq);
  if (spec.coupling == Coupling::affine &&
      (impl->P.rows() != model.nq || impl->P.cols() != impl->n || impl->c.size() != model.nq)) {
    throw std::invalid_argument("affine coupling: expected P (nq_full, n) and c (nq_full,)");
  }
  RobotModel out;
  out.nv = impl->n;
  out.nq_full = model.nq;
  out.effort_limits = spec.effort_limits;
  out.name = spec.name;
  out.impl = impl;
  return out;
}

RobotData make_robot_data(const RobotModel& model) {
  const RobotModelImpl& m = *model.impl;
  RobotData out;
  out.impl = std::make_shared<RobotDataImpl>(m);
  const int n = m.n;
  Terms& t = out.terms;
  t.g = t.h = t.c = Vec::Zero(n);
  t.M = Mat::Zero(n, n);
  t.J = Mat::Zero(6, n);
  out.q_full = m.q_full_start;
  return out;
}

namespace {

// Loop residuals and their Jacobian at q_full into d.r, d.Jc (Closure.constraint).
void constraint(const RobotModelImpl& m, RobotDataImpl& d, const Vec& q_full) {
  pin::computeJointJacobians(m.model, d.data, q_full);
  pin::updateFramePlacements(m.model, d.data);
  for (std::size_t k = 0; k < m.loops.size(); ++k) {
    const auto [a, b] = m.loops[k];
    const int row = 3 * static_cast<int>(k);
    d.r.segment<3>(row) = d.data.oMf[a].translation() - d.data.oMf[b].translation();
    d.Jframe.setZero();
    pin::getFrameJacobian(m.model, d.data, a, LWA, d.Jframe);
    d.Jc.middleRows<3>(row) = d.Jframe.topRows<3>();
    d.Jframe.setZero();
    pin::getFrameJacobian(m.model, d.data, b, LWA, d.Jframe);
    d.Jc.middleRows<3>(row) -= d.Jframe.topRows<3>();
  }
}

Mat passive_columns(const Mat& Jc, const Eigen::VectorXi& index) {
  Mat out(Jc.rows(), index.size());
  for (int k = 0; k < index.size(); ++k) out.col(k) = Jc.col(index[k]);
  return out;
}

// Gauss-Newton on the passive joints (Closure._newton); d.r, d.Jc at the result.
void newton(const RobotModelImpl& m, RobotDataImpl& d, Vec& q_full) {
  for (int it = 0; it < kNewtonIterations; ++it) {
    constraint(m, d, q_full);
    if (d.r.dot(d.r) < kNewtonTolerance * kNewtonTolerance) return;
    d.cod.compute(passive_columns(d.Jc, m.ip));
    const Vec step = d.cod.solve(d.r);
    for (int k = 0; k < m.ip.size(); ++k) q_full[m.ip[k]] -= step[k];
  }
  constraint(m, d, q_full);
}

double worst_residual(const Vec& r) {
  double worst = 0.0;
  for (int k = 0; k + 2 < r.size(); k += 3) worst = std::max(worst, r.segment<3>(k).norm());
  return worst;
}

// Closure.coupling: the loops closed at q (warm start along the last tangent), S and the
// passive joints' pseudo-inverse at the solution, into d.
void solve_coupling(const RobotModelImpl& m, RobotDataImpl& d, const VecIn& q) {
  Vec start = d.last_full;
  Vec dq(m.n);
  for (int i = 0; i < m.n; ++i) dq[i] = q[i] - start[m.ia[i]];
  if (d.has_S && dq.cwiseAbs().maxCoeff() < kPredictStep) start += d.S * dq;
  Vec q0(m.n);
  for (int i = 0; i < m.n; ++i) q0[i] = start[m.ia[i]];
  double span = 0.0;
  for (int i = 0; i < m.n; ++i) span = std::max(span, std::abs(q[i] - q0[i]));
  const int steps = std::max(1, static_cast<int>(std::ceil(span / kSolveStep)));
  Vec q_full = start;
  for (int k = 1; k <= steps; ++k) {
    for (int i = 0; i < m.n; ++i) q_full[m.ia[i]] = q0[i] + (q[i] - q0[i]) * k / steps;
    newton(m, d, q_full);
  }
  const double residual = worst_residual(d.r);
  if (residual > kClosedTolerance) {
    throw std::runtime_error(m.model.name + ": loop closure did not converge (residual " +
                             std::to_string(residual) + " m)");
  }
  d.last_full = q_full;
  d.S.setZero();
  for (int i = 0; i < m.n; ++i) d.S(m.ia[i], i) = 1.0;
  d.cod.compute(passive_columns(d.Jc, m.ip));
  d.Jp_pinv = d.cod.pseudoInverse();
  const Mat Sp = -d.Jp_pinv * passive_columns(d.Jc, m.ia);
  for (int k = 0; k < m.ip.size(); ++k) d.S.row(m.ip[k]) = Sp.row(k);
  d.has_S = true;
}

// a_full = S a + bias keeps the loops closed (Closure._acceleration_bias).
void acceleration_bias(const RobotModelImpl& m, RobotDataImpl& d, const Vec& q_full) {
  pin::forwardKinematics(m.model, d.data, q_full, d.v_full, d.zero);
  Vec jcdot_v(3 * m.loops.size());
  for (std::size_t k = 0; k < m.loops.size(); ++k) {
    const auto [a, b] = m.loops[k];
    jcdot_v.segment<3>(3 * k) =
        pin::getFrameClassicalAcceleration(m.model, d.data, a, LWA).linear() -
        pin::getFrameClassicalAcceleration(m.model, d.data, b, LWA).linear();
  }
  const Vec bp = -d.Jp_pinv * jcdot_v;
  d.bias.setZero();
  for (int k = 0; k < m.ip.size(); ++k) d.bias[m.ip[k]] = bp[k];
}

// One pass over the tree for what crba and nonLinearEffects give (data.oMi, the joints' world
// subspaces data.J, M with the armature, the momentum map data.Ag, C v + g in data.nle):
// Pinocchio's two passes each compute every joint's placement (its sincos, two SE3 products)
// through the joint variant, and crba forms M's rows by dynamic-size block products, which on
// a 7-9 joint arm cost more than the arithmetic. Every joint here has one dof, a revolute or
// prismatic one about `axis` (make_robot_model adds no other). Forward: placements, subspaces
// and world inertias, with Newton-Euler's velocities, bias accelerations (a = 0, the base
// accelerating against gravity) and forces at the world origin (a subspace moves with its
// body: its rate is v_parent x S qdot); backward: composite inertias, M and the joint forces.
void tree_terms(const RobotModelImpl& m, pin::Data& data, const Vec& q, const Vec& v) {
  const pin::Model& model = m.model;
  const auto n = static_cast<pin::JointIndex>(model.njoints);
  data.ov[0].setZero();
  data.oa_gf[0] = -model.gravity;
  for (pin::JointIndex i = 1; i < n; ++i) {
    const pin::JointIndex parent = model.parents[i];
    const int k = model.idx_vs[i];
    const pin::SE3& jMi = model.jointPlacements[i];
    pin::SE3& liMi = data.liMi[i];
    const Vec3& axis = m.axis[i];
    if (m.prismatic[i]) {
      liMi.rotation() = jMi.rotation();
      liMi.translation() = jMi.translation() + jMi.rotation() * (axis * q[model.idx_qs[i]]);
    } else {
      Eigen::Matrix3d R;
      pin::toRotationMatrix(axis, q[model.idx_qs[i]], R);
      liMi.rotation().noalias() = jMi.rotation() * R;
      liMi.translation() = jMi.translation();
    }
    pin::SE3& oMi = data.oMi[i];
    oMi = parent > 0 ? data.oMi[parent] * liMi : liMi;
    const Vec3 along = oMi.rotation() * axis;
    if (m.prismatic[i]) {
      data.J.col(k) << along, Vec3::Zero();
    } else {
      data.J.col(k) << oMi.translation().cross(along), along;
    }
    data.oinertias[i] = oMi.act(model.inertias[i]);
    data.oYcrb[i] = data.oinertias[i];
    const pin::Motion Sv(data.J.col(k) * v[k]);
    data.ov[i] = data.ov[parent] + Sv;
    data.oa_gf[i] = data.oa_gf[parent] + data.ov[parent].cross(Sv);
    const pin::Inertia& Y = data.oinertias[i];
    data.of[i] = Y * data.oa_gf[i] + data.ov[i].cross(Y * data.ov[i]);
  }
  for (pin::JointIndex i = n - 1; i > 0; --i) {
    const int k = model.idx_vs[i];
    const pin::Motion S(data.J.col(k));
    data.Ag.col(k) = (data.oYcrb[i] * S).toVector();
    // M's row k over the subtree of i (contiguous from k; its columns are formed already)
    for (int c = k; c < k + data.nvSubtree[i]; ++c) data.M(k, c) = data.J.col(k).dot(data.Ag.col(c));
    data.M(k, k) += model.armature[k];
    data.nle[k] = data.J.col(k).dot(data.of[i].toVector());
    const pin::JointIndex parent = model.parents[i];
    if (parent > 0) {
      data.oYcrb[parent] += data.oYcrb[i];
      data.of[parent] += data.of[i];
    }
  }
}

// q_full (and v_full, bias) of actuated (q, v); d.S valid for the non-serial couplings.
void couple(const RobotModelImpl& m, RobotData& out, const VecIn& q, const VecIn* v) {
  RobotDataImpl& d = *out.impl;
  switch (m.coupling) {
    case Coupling::serial:
      out.q_full = q;
      if (v) d.v_full = *v;
      break;
    case Coupling::affine:
      // P's nonzeros only: dense (nq_full, n) matrix-vector calls cost 2.6 % of the period
      // (perf) for the MTM's 13 multiply-adds each.
      out.q_full.setZero();
      coupling_times(m.P_nz, q, out.q_full);
      out.q_full += m.c;
      if (v) {
        d.v_full.setZero();
        coupling_times(m.P_nz, *v, d.v_full);
      }
      break;
    case Coupling::solved:
      solve_coupling(m, d, q);
      out.q_full = d.last_full;
      if (v) {
        d.v_full.noalias() = d.S * *v;
        acceleration_bias(m, d, out.q_full);
      }
      break;
  }
}

void subtract_springs(const RobotModelImpl& m, const RobotData& out, bool projected, Vec& tau) {
  const Vec full = -(m.spring_k.array() * (out.q_full - m.spring_q_eq).array()).matrix();
  if (projected) {
    tau -= out.impl->S.transpose() * full;
  } else {
    tau -= full;
  }
}

}  // namespace

namespace {
void check_size(const char* what, const VecIn& x, int n) {
  if (x.size() != n) {
    throw std::invalid_argument(std::string(what) + ": expected " + std::to_string(n) +
                                " values (one per actuated joint), got " + std::to_string(x.size()));
  }
}
}  // namespace

void compute_terms(const RobotModel& model, RobotData& out, const VecIn& q, const VecIn& v) {
  check_size("q", q, model.nv);
  check_size("v", v, model.nv);
  const RobotModelImpl& m = *model.impl;
  RobotDataImpl& d = *out.impl;
  pin::Data& data = d.data;
  Terms& t = out.terms;
  couple(m, out, q, &v);
  const bool projected = m.coupling != Coupling::serial;
  // One pass, only what the period reads (computeAllTerms does one too but also forms dJ, the
  // momentum map's derivative and the energies, never read here).
  tree_terms(m, data, out.q_full, d.v_full);
  // g = -Ag_lin^T g0 (computeAllTerms' own formula): Ag's linear rows are each subtree's mass
  // times its centre of mass' velocity per unit joint rate.
  data.g.noalias() = -data.Ag.topRows<3>().transpose() * m.model.gravity.linear();
  t.oMee = pin::updateFramePlacement(m.model, data, m.ee).toHomogeneousMatrix();
  // The tip joint's velocity and bias acceleration (a = 0) in its own frame, as Pinocchio's
  // frame acceleration reads them: the pass above has them at the world origin, with -g0.
  const pin::JointIndex tip = m.model.frames[m.ee].parentJoint;
  data.v[tip] = data.oMi[tip].actInv(data.ov[tip]);
  data.a[tip] = data.oMi[tip].actInv(data.oa_gf[tip] + m.model.gravity);
  t.Jdot_v = pin::getFrameClassicalAcceleration(m.model, data, m.ee, LWA).toVector();
  if (m.coupling != Coupling::affine) {  // the products below read the whole of M
    data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  }
  d.Jframe.setZero();
  pin::getFrameJacobian(m.model, data, m.ee, LWA, d.Jframe);
  const Vec& nle = data.nle;
  if (m.coupling == Coupling::affine) {
    // P is constant and sparse (a parallelogram adds a few entries to a selection): for the
    // MTM its 13 nonzeros make these products a fifth of the dense ones' arithmetic.
    const std::vector<Nonzero>& P = m.P_nz;
    t.J.setZero();
    times_coupling(P, d.Jframe, t.J);
    t.h.setZero();
    coupling_transpose_times(P, nle, t.h);
    t.g.setZero();
    coupling_transpose_times(P, data.g, t.g);
    // P^T M P's upper half straight from the tree pass's upper half of M, then the mirror:
    // no M P in between and no mirror of the tree's M.
    t.M.setZero();
    for (const CoupledEntry& e : m.PtMP) t.M(e.j, e.k) += e.w * data.M(e.i, e.l);
    t.M.triangularView<Eigen::StrictlyLower>() = t.M.transpose().triangularView<Eigen::StrictlyLower>();
  } else if (m.coupling == Coupling::solved) {
    // Coefficient-wise (lazy) products: these matrices are a few rows wide, where Eigen's
    // blocked kernels cost more in packing than they save.
    const Mat& S = d.S;
    t.J.noalias() = d.Jframe.lazyProduct(S);
    // The passive joints' bias acceleration: a_full = S a + bias, so the tip's gets J bias
    // and the torques M bias (the pass above ran with a = 0).
    t.Jdot_v.noalias() += d.Jframe.lazyProduct(d.bias);
    d.h_full = nle;
    d.h_full.noalias() += data.M.lazyProduct(d.bias);
    t.h.noalias() = S.transpose().lazyProduct(d.h_full);
    d.MS.noalias() = data.M.lazyProduct(S);
    t.M.noalias() = S.transpose().lazyProduct(d.MS);
    t.g.noalias() = S.transpose().lazyProduct(data.g);
  } else {
    t.J = d.Jframe;
    t.h = nle;
    t.M = data.M;
    t.g = data.g;
  }
  if (m.springs) {
    subtract_springs(m, out, projected, t.g);
    subtract_springs(m, out, projected, t.h);
  }
  t.c = t.h - t.g;
}

void compute_gravity(const RobotModel& model, RobotData& out, const VecIn& q) {
  check_size("q", q, model.nv);
  const RobotModelImpl& m = *model.impl;
  RobotDataImpl& d = *out.impl;
  couple(m, out, q, nullptr);
  const Vec& g_full = pin::computeGeneralizedGravity(m.model, d.data, out.q_full);
  const bool projected = m.coupling != Coupling::serial;
  if (projected) {
    out.terms.g.noalias() = d.S.transpose() * g_full;
  } else {
    out.terms.g = g_full;
  }
  if (m.springs) subtract_springs(m, out, projected, out.terms.g);
}

void compute_kinematics(const RobotModel& model, RobotData& out, const VecIn& q) {
  check_size("q", q, model.nv);
  const RobotModelImpl& m = *model.impl;
  RobotDataImpl& d = *out.impl;
  couple(m, out, q, nullptr);
  pin::computeJointJacobians(m.model, d.data, out.q_full);  // the forward kinematics too
  out.terms.oMee = pin::updateFramePlacement(m.model, d.data, m.ee).toHomogeneousMatrix();
  d.Jframe.setZero();
  pin::getFrameJacobian(m.model, d.data, m.ee, LWA, d.Jframe);
  Mat& J = out.terms.J;
  switch (m.coupling) {
    case Coupling::serial:
      J = d.Jframe;
      break;
    case Coupling::affine:
      J.setZero(6, m.n);
      times_coupling(m.P_nz, d.Jframe, J);
      break;
    case Coupling::solved:
      J.noalias() = d.Jframe.lazyProduct(d.S);
      break;
  }
}

}  // namespace dvrk
