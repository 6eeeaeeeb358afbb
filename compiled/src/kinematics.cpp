#include "dvrk/kinematics.hpp"

#include <Eigen/LU>
#include <pinocchio/spatial.hpp>

namespace dvrk {

namespace {
Vec6 pose_error(const Mat4& T_d, const Mat4& T) {
  Vec6 e;
  e.head<3>() = T_d.topRightCorner<3, 1>() - T.topRightCorner<3, 1>();
  const Eigen::Matrix3d R = T_d.topLeftCorner<3, 3>() * T.topLeftCorner<3, 3>().transpose();
  e.tail<3>() = pinocchio::log3(R);
  return e;
}
}  // namespace

IkResult inverse_kinematics(const RobotModel& model, RobotData& data, const Mat4& T_d,
                            const VecIn& q0, const VecIn& lower, const VecIn& upper,
                            const IkSettings& settings) {
  IkResult out;
  Vec& q = out.q;
  q = q0.cwiseMax(lower).cwiseMin(upper);
  compute_kinematics(model, data, q);
  Vec6 e = pose_error(T_d, data.terms.oMee);
  const double damping2 = settings.damping * settings.damping;
  for (int k = 0; k < settings.iterations; ++k) {
    if (e.head<3>().norm() < settings.tolerance_p && e.tail<3>().norm() < settings.tolerance_r) {
      break;
    }
    const Mat& J = data.terms.J;
    Mat6 A = J * J.transpose();
    A.diagonal().array() += damping2;
    Vec dq = J.transpose() * A.partialPivLu().solve(e);  // numpy.linalg.solve: LU, pivoted
    const double biggest = dq.cwiseAbs().maxCoeff();
    if (biggest > settings.step) dq *= settings.step / biggest;
    q = (q + dq).cwiseMax(lower).cwiseMin(upper);
    compute_kinematics(model, data, q);
    e = pose_error(T_d, data.terms.oMee);
  }
  out.dp = e.head<3>().norm();
  out.dr = e.tail<3>().norm();
  return out;
}

}  // namespace dvrk
