#include "dvrk/laws.hpp"

#include <pinocchio/spatial.hpp>

namespace dvrk {

namespace {

void step_filters(std::initializer_list<GainFilter*> filters, double dt, bool* moved = nullptr) {
  for (GainFilter* f : filters) {
    if (f->present && !f->settled) {
      update_gain_filter(*f, dt);
      if (moved) *moved = true;
    }
  }
}

// Rotation vector of R_a R_b^T (3,) [rad].
Vec3 log3_of(const Eigen::Matrix3d& Ra, const Eigen::Matrix3d& Rb) {
  const Eigen::Matrix3d R = Ra * Rb.transpose();
  return pinocchio::log3(R);
}

// X <- L^-1 X for the lower triangle L of `LL` (n, n), a row of X at a time (for a 7-joint
// arm's six task axes, one 6-wide vector operation per entry of L): Eigen's triangular
// solves, per column (0.5 us for the six here) or blocked, spend more on loop and packing
// set-up than on the 150-odd multiply-adds.
template <typename Factor, typename Rows>
void forward_substitute(const Factor& LL, Rows& X) {
  for (int i = 0; i < X.rows(); ++i) {
    for (int k = 0; k < i; ++k) X.row(i) -= LL(i, k) * X.row(k);
    X.row(i) /= LL(i, i);
  }
}

// TaskInertia.__call__: Lambda from Cholesky factors, eigenvalues capped near a singularity;
// leaves llt_A holding the factor of Lambda^-1 and Y = L^-1 J^T (M = L L^T), so that
// J M^-1 J^T = Y^T Y: one triangular solve per task axis instead of two.
void cholesky_task_inertia(ImpedanceLaw& law, const Mat& M, const Mat& J) {
  law.llt_M.compute(M);
  law.Y = J.transpose();
  forward_substitute(law.llt_M.matrixLLT(), law.Y);
  const Mat6 A = law.Y.transpose().lazyProduct(law.Y);
  law.llt_A.compute(A);
  if (law.llt_A.info() == Eigen::Success) {
    // Lambda = A^-1 = L_A^-T L_A^-1: one forward substitution and a fixed-size product, not
    // six two-sided solves (Lambda exactly symmetric too: entry ij and ji sum the same terms).
    Eigen::Matrix<double, 6, 6, Eigen::RowMajor> Linv = Mat6::Identity();
    forward_substitute(law.llt_A.matrixLLT(), Linv);
    law.Lambda.noalias() = Linv.transpose().lazyProduct(Linv);
    if (law.Lambda.diagonal().sum() <= law.max_task_inertia) {
      law.capped = false;
      return;
    }
  }
  law.capped = true;
  law.eig.compute(0.5 * (A + A.transpose()));
  const Vec6 w = law.eig.eigenvalues().cwiseMax(1.0 / law.max_task_inertia);
  const Mat6& V = law.eig.eigenvectors();
  law.llt_A.compute((V * w.asDiagonal()) * V.transpose());
  law.Lambda = (V * w.cwiseInverse().asDiagonal()) * V.transpose();
}

// TaskInertia.solve: Lambda and f = Lambda (J M^-1 b - r). The reference solves the KKT system (a third of the numpy calls of the Cholesky form); here
// the Cholesky form with its 6x6 fixed-size factor is the cheaper one, and the two agree to
// rounding wherever the KKT form is accepted (Lambda positive definite, under the cap).
Vec6 solve_task_inertia(ImpedanceLaw& law, const Mat& M, const Mat& J) {
  cholesky_task_inertia(law, M, J);
  law.Lb = law.b;  // J M^-1 b = Y^T (L^-1 b)
  forward_substitute(law.llt_M.matrixLLT(), law.Lb);
  Vec6 f = law.Y.transpose().lazyProduct(law.Lb);
  f -= law.r;
  return law.Lambda * f;
}

// D giving zeta in every mode of (Lambda, K): task_space.modal_damping_from_factor.
void modal_damping(ImpedanceLaw& law) {
  const Mat6 L = law.llt_A.matrixL();
  law.eig_modal.compute(L.transpose() * (law.K.asDiagonal() * L));
  const Mat6 G = law.Lambda * (L * law.eig_modal.eigenvectors());
  const Vec6 root = law.eig_modal.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  law.modal_D = (G * root.asDiagonal()) * G.transpose();
  law.modal_D.array() *= law.Z2.array();
}

}  // namespace

void init_impedance(ImpedanceLaw& law, int n) {
  law.llt_M = Eigen::LLT<Mat>(n);
  law.Y.setZero(n, 6);
  law.Lb = Vec::Zero(n);
  law.b = Vec::Zero(n);
  law.s = Vec::Zero(n);
  law.tau0 = Vec::Zero(n);
}

void refresh_impedance(ImpedanceLaw& law, int n) {
  law.K = law.stiffness.value;
  law.inertia_inv = law.shaped ? Vec6(law.inertia.value.cwiseInverse()) : Vec6::Zero();
  law.damping_from_lambda = false;
  if (!law.use_ratio) {
    law.D = law.damping.value;
  } else if (law.shaped) {
    law.D = 2.0 * law.damping_ratio.value.array() *
            (law.inertia.value.array() * law.K.array()).sqrt();
  } else {
    law.damping_from_lambda = true;
    const Vec6 z = law.damping_ratio.value;
    law.c_ratio = 4.0 * z.array() * z.array() * law.K.array();
    law.Z2 = 2.0 * (z * z.transpose()).array().sqrt();
  }
  law.sided = law.stiffness_negative.present || law.damping_negative.present;
  if (law.sided) {  // CartesianImpedance._side_gains
    law.K_pos = law.K;
    law.K_neg = law.K;
    if (law.stiffness_negative.present) law.K_neg = law.stiffness_negative.value;
    if (!law.use_ratio) {
      law.D_pos = law.damping.value;
      law.D_neg = law.D_pos;
      if (law.damping_negative.present) law.D_neg = law.damping_negative.value;
    } else if (law.shaped) {
      const Vec6& z = law.damping_ratio.value;
      law.D_pos = 2.0 * z.array() * (law.inertia.value.array() * law.K_pos.array()).sqrt();
      law.D_neg = 2.0 * z.array() * (law.inertia.value.array() * law.K_neg.array()).sqrt();
    } else {
      const Vec6& z = law.damping_ratio.value;
      law.c_pos = 4.0 * z.array() * z.array() * law.K_pos.array();
      law.c_neg = 4.0 * z.array() * z.array() * law.K_neg.array();
    }
  }
  const Vec& Kn = law.nullspace_stiffness.value;
  const Vec& Dn = law.nullspace_damping.value;
  law.null_on = n > 6 && ((Kn.array() != 0.0).any() || (Dn.array() != 0.0).any());
}

void gravity_torque(GravityLaw& law, const Terms& terms, double dt, Vec& tau) {
  tau = terms.g;
  apply_torque_limits(law.limits, tau, dt);
}

void joint_torque(JointLaw& law, const Terms& terms, const VecIn& q, const VecIn& v,
                  const Vec& q_hold, double dt, Vec& tau) {
  step_filters({&law.stiffness, &law.damping}, dt);
  if (law.computed_torque) {
    Vec& a = law.a;
    a = law.stiffness.value.cwiseProduct(q_hold - q);
    a -= law.damping.value.cwiseProduct(v);
    tau.noalias() = terms.M * a;
    tau += terms.c;
  } else {
    tau = law.stiffness.value.cwiseProduct(q_hold - q);
    tau += law.damping.value.cwiseProduct(-v);
  }
  if (law.use_gravity_compensation) tau += terms.g;
  apply_torque_limits(law.limits, tau, dt);
}

void pd_baseline_torque(PDBaselineLaw& law, const Terms& terms, const VecIn& v,
                        const CartesianTarget& target, double dt, Vec& tau) {
  step_filters({&law.stiffness, &law.damping, &law.joint_damping}, dt);
  const Mat& J = terms.J;
  law.e.head<3>() = terms.oMee.topRightCorner<3, 1>() - target.oMd.topRightCorner<3, 1>();
  law.e.tail<3>() = log3_of(terms.oMee.topLeftCorner<3, 3>(), target.oMd.topLeftCorner<3, 3>());
  Vec6 e_dot = J * v;
  e_dot -= target.v_d;
  Vec6 F = law.stiffness.value.cwiseProduct(law.e);
  F += law.damping.value.cwiseProduct(e_dot);
  F = -F;
  tau.noalias() = J.transpose() * F;
  if ((law.joint_damping.target.array() != 0.0).any()) {
    tau -= law.joint_damping.value.cwiseProduct(v);
  }
  if (law.use_gravity_compensation) tau += terms.g;
  apply_torque_limits(law.limits, tau, dt);
}

void impedance_torque(ImpedanceLaw& law, const Terms& terms, const VecIn& q, const VecIn& v,
                      const CartesianTarget& target, const Vec6* F_ext, double dt, Vec& tau) {
  const int n = static_cast<int>(q.size());
  bool moved = false;
  step_filters({&law.stiffness, &law.damping, &law.damping_ratio, &law.inertia,
                &law.nullspace_stiffness, &law.nullspace_damping, &law.stiffness_negative,
                &law.damping_negative},
               dt, &moved);
  if (moved) refresh_impedance(law, n);
  const Mat& J = terms.J;
  // -e = [p_d - p; log3(R_d R^T)], -e_dot = v_d - J v
  law.ne.head<3>() = target.oMd.topRightCorner<3, 1>() - terms.oMee.topRightCorner<3, 1>();
  law.ne.tail<3>() = log3_of(target.oMd.topLeftCorner<3, 3>(), terms.oMee.topLeftCorner<3, 3>());
  law.ne_dot.noalias() = J.lazyProduct(v);
  law.ne_dot = target.v_d - law.ne_dot;
  if (law.sided) {  // the side of each axis' error: e_i > tolerance (-e_i < -tol) positive
    for (int i = 0; i < 6; ++i) {
      const bool positive = law.ne[i] < -kSideTolerance;
      law.K[i] = positive ? law.K_pos[i] : law.K_neg[i];
      if (law.damping_from_lambda) {
        law.c_ratio[i] = positive ? law.c_pos[i] : law.c_neg[i];
      } else {
        law.D[i] = positive ? law.D_pos[i] : law.D_neg[i];
      }
    }
  }
  if (law.q_null.size() != n) law.q_null = q;
  // s: the joint torque added to J^T F (posture tau_0, gravity); b, r: what the task force
  // cancels (C v - tau_0 and Jdot v - a_d; feed-forward).
  law.s.setZero();
  law.b.setZero();
  law.r.setZero();
  if (law.null_on) {
    Vec& tau0 = law.tau0;
    tau0 = law.nullspace_stiffness.value.cwiseProduct(law.q_null - q) -
           law.nullspace_damping.value.cwiseProduct(v);
    law.s += tau0;
    law.b -= tau0;
  }
  if (law.use_gravity_compensation) law.s += terms.g;
  if (law.use_feedforward) {
    law.b += terms.c;
    law.r = terms.Jdot_v - target.a_d;
  }
  Vec6 W_y = law.K.cwiseProduct(law.ne);  // K (-e) + D (-e_dot), D diagonal
  if (law.shaped) {
    W_y += law.D.cwiseProduct(law.ne_dot);
    if (F_ext) W_y += *F_ext;
    law.r -= W_y.cwiseProduct(law.inertia_inv);
    law.F = solve_task_inertia(law, terms.M, J);
    if (F_ext) law.F -= *F_ext;
  } else if (law.damping_from_lambda && law.modal) {
    law.F = solve_task_inertia(law, terms.M, J);
    modal_damping(law);
    law.F += W_y;
    law.F += law.modal_D * law.ne_dot;
  } else {
    law.F = solve_task_inertia(law, terms.M, J);
    if (law.damping_from_lambda) {
      law.D = (law.Lambda.diagonal().array() * law.c_ratio.array()).sqrt();
    }
    W_y += law.D.cwiseProduct(law.ne_dot);
    law.F += W_y;
  }
  tau.noalias() = J.transpose().lazyProduct(law.F);
  tau += law.s;
  apply_torque_limits(law.limits, tau, dt);
}

}  // namespace dvrk
