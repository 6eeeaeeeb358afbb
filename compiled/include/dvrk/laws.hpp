// The control laws (dvrk_impedance.control.laws, .impedance, .task_space) as free functions
// on a law's parameters and workspace, and the robot terms of the period. Conventions as the
// reference: base-frame (6,) task vectors [linear; angular], e = x - x_d, F_ext the wrench the
// environment puts on the robot at the tip.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "dvrk/limits.hpp"
#include "dvrk/robot_terms.hpp"

namespace dvrk {

// Desired tip motion in the base frame: pose, twist, acceleration.
struct CartesianTarget {
  Mat4 oMd = Mat4::Identity();
  Vec6 v_d = Vec6::Zero();
  Vec6 a_d = Vec6::Zero();
};

// tau = g(q)
struct GravityLaw {
  TorqueLimits limits;
};

// JointPD: tau = Kp (q_d - q) + Kd (v_d - v) [+ g]; computed torque: tau = M (a_d + Kp e +
// Kd e_dot) + C v [+ g]. The joint target is a hold (v_d = a_d = 0).
struct JointLaw {
  bool computed_torque = false;
  bool use_gravity_compensation = true;
  GainFilter stiffness, damping;
  TorqueLimits limits;
  Vec a;  // workspace: the commanded joint acceleration (computed torque)
};

// The paper's stiff Cartesian PD baseline: tau = -J^T (Kp e + Kd e_dot) - D_q v [+ g].
struct PDBaselineLaw {
  bool use_gravity_compensation = true;
  GainFilter stiffness, damping, joint_damping;
  TorqueLimits limits;
  Vec6 e = Vec6::Zero();
};

// Cartesian impedance with inertia shaping (CartesianImpedance's docstring has the law).
// e_i above this [m or rad] is an axis' positive side (impedance.SIDE_TOLERANCE).
constexpr double kSideTolerance = 1e-12;

struct ImpedanceLaw {
  // configuration (pushed from the reference's set_gains)
  GainFilter stiffness, damping, damping_ratio, inertia, nullspace_stiffness, nullspace_damping;
  // The negative side's K and D (the dVRK's servo_ci): absent (present = false), the side is
  // the positive one; axis i takes the positive side's gains where e_i > 0, else these.
  GainFilter stiffness_negative, damping_negative;
  bool use_ratio = true;    // damping from damping_ratio, else given
  bool shaped = false;      // M_d given (the inertia filter), else M_d = Lambda
  bool modal = false;       // damping_design "modal"
  bool use_gravity_compensation = true;
  bool use_feedforward = true;
  double max_task_inertia = 1e3;
  Vec q_null;               // empty: the first q
  TorqueLimits limits;
  // derived from the applied gains (refresh_impedance)
  Vec6 K = Vec6::Zero(), D = Vec6::Zero(), inertia_inv = Vec6::Zero(), c_ratio = Vec6::Zero();
  Mat6 Z2 = Mat6::Zero();
  bool damping_from_lambda = false;
  bool null_on = false;
  bool sided = false;  // per-side gains: K, D (or c_ratio) picked each period from these
  Vec6 K_neg = Vec6::Zero(), K_pos = Vec6::Zero(), D_neg = Vec6::Zero(), D_pos = Vec6::Zero();
  Vec6 c_neg = Vec6::Zero(), c_pos = Vec6::Zero();
  // outputs of the last period
  Vec6 ne = Vec6::Zero(), ne_dot = Vec6::Zero(), F = Vec6::Zero();
  Mat6 Lambda = Mat6::Identity(), modal_D = Mat6::Zero();
  bool capped = false;
  // workspace
  Eigen::LLT<Mat> llt_M;
  // L^-1 J^T (M = L L^T), row-major: the forward substitution updates a row of six at a time
  Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> Y;
  Vec Lb;  // L^-1 b
  Eigen::LLT<Mat6> llt_A;
  Eigen::SelfAdjointEigenSolver<Mat6> eig, eig_modal;
  Vec b, s, tau0;
  Vec6 r = Vec6::Zero();
};

// Per-period constants from the applied gains (after a change or a filter step).
void refresh_impedance(ImpedanceLaw& law, int n);

// Size the workspace for n joints (once, before the first period).
void init_impedance(ImpedanceLaw& law, int n);

// One period of each law: tau (n,) [N m] for (q, v) with the period's robot terms, limited.
void gravity_torque(GravityLaw& law, const Terms& terms, double dt, Vec& tau);
void joint_torque(JointLaw& law, const Terms& terms, const VecIn& q, const VecIn& v,
                  const Vec& q_hold, double dt, Vec& tau);
void pd_baseline_torque(PDBaselineLaw& law, const Terms& terms, const VecIn& v,
                        const CartesianTarget& target, double dt, Vec& tau);
void impedance_torque(ImpedanceLaw& law, const Terms& terms, const VecIn& q, const VecIn& v,
                      const CartesianTarget& target, const Vec6* F_ext, double dt, Vec& tau);

}  // namespace dvrk
