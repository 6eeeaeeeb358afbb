// The Python module dvrk_impedance._compiled: converts and forwards, nothing else.
#include <mujoco/mujoco.h>
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <stdexcept>

#include "dvrk/controller.hpp"
#include "dvrk/joint_state.hpp"
#include "dvrk/kinematics.hpp"
#include "dvrk/run.hpp"
#include "dvrk/state_messages.hpp"
#include "dvrk/timing.hpp"

namespace py = pybind11;
using namespace dvrk;

using JointTuple = std::tuple<int, bool, Vec3, Mat4, double, Vec3, Eigen::Matrix3d, std::string>;
using FrameTuple = std::pair<int, Mat4>;

namespace {

RobotModel robot_model(const std::vector<JointTuple>& joints, const Vec& armature,
                       const Vec3& gravity, const FrameTuple& ee,
                       const std::vector<std::pair<FrameTuple, FrameTuple>>& loop_frames,
                       const std::string& coupling, const Eigen::VectorXi& ia,
                       const Eigen::VectorXi& ip, const Mat& P, const Vec& c, const Vec& spring_k,
                       const Vec& spring_q_eq, const Vec& q_full_start, const Vec& effort_limits,
                       const std::string& name) {
  RobotSpec spec;
  for (const auto& [parent, prismatic, axis, placement, mass, com, inertia, joint] : joints) {
    spec.joints.push_back({parent, prismatic, axis, placement, mass, com, inertia, joint});
  }
  spec.armature = armature;
  spec.gravity = gravity;
  spec.ee = {ee.first, ee.second};
  for (const auto& [a, b] : loop_frames) {
    spec.loop_frames.emplace_back(FrameSpec{a.first, a.second}, FrameSpec{b.first, b.second});
  }
  if (coupling == "serial") {
    spec.coupling = Coupling::serial;
  } else if (coupling == "affine") {
    spec.coupling = Coupling::affine;
  } else if (coupling == "solved") {
    spec.coupling = Coupling::solved;
  } else {
    throw std::invalid_argument("coupling: expected serial, affine or solved, got " + coupling);
  }
  spec.ia = ia;
  spec.ip = ip;
  spec.P = P;
  spec.c = c;
  spec.spring_k = spring_k;
  spec.spring_q_eq = spring_q_eq;
  spec.q_full_start = q_full_start;
  spec.effort_limits = effort_limits;
  spec.name = name;
  return make_robot_model(spec);
}

using VecRef = Eigen::Ref<const Vec>;

WorldLayout world_layout(std::uintptr_t model, std::uintptr_t data, int n_substeps,
                         long long period_ns, int site, int ee_body, const Eigen::VectorXi& qadr,
                         const Eigen::VectorXi& dadr, const Eigen::VectorXi& act,
                         const std::vector<int>& object_bodies, const std::vector<bool>& distal,
                         bool can_touch, const Eigen::Matrix3d& R_wb, const Vec3& p_wb,
                         const Vec& effort_limits) {
  disable_step_timers();
  WorldLayout w;
  w.m = reinterpret_cast<const mjModel*>(model);
  w.d = reinterpret_cast<mjData*>(data);
  w.n_substeps = n_substeps;
  w.period_ns = period_ns;
  w.site = site;
  w.ee_body = ee_body;
  w.qadr = qadr;
  w.dadr = dadr;
  w.act = act;
  w.object_bodies = object_bodies;
  w.distal_geom.assign(distal.begin(), distal.end());
  w.can_touch = can_touch;
  w.R_wb = R_wb;
  w.p_wb = p_wb;
  w.effort_limits = effort_limits;
  return w;
}

// (records, channels, log times, offsets) for BagWriter.write_records; the recording emptied.
py::tuple take_records(Recording& rec) {
  py::bytes blob(reinterpret_cast<const char*>(rec.records.data()), rec.records.size());
  // numpy arrays, not lists: thousands of Python ints a call cost more than the bag
  auto array = [](const auto& v) { return py::array(v.size(), v.data()); };
  auto out = py::make_tuple(blob, array(rec.channel), array(rec.log_time), array(rec.offset));
  rec.clear();
  return out;
}

// A bytes object's buffer, not copied (a raw subscription's message).
std::pair<const std::uint8_t*, std::size_t> buffer_of(const py::bytes& data) {
  char* buf = nullptr;
  Py_ssize_t size = 0;
  if (PyBytes_AsStringAndSize(data.ptr(), &buf, &size) != 0) {
    throw py::error_already_set();
  }
  return {reinterpret_cast<const std::uint8_t*>(buf), static_cast<std::size_t>(size)};
}

MessageTemplate message_template(py::bytes bytes, int stamp_offset,
                                 const std::vector<std::pair<int, int>>& runs, int channel,
                                 std::uint32_t sequence) {
  const std::string raw = bytes;
  return MessageTemplate{{raw.begin(), raw.end()}, stamp_offset, runs, channel, sequence};
}

}  // namespace

PYBIND11_MODULE(_compiled, m) {
  m.doc() = "The compiled per-period core: robot terms, laws, trajectories, the controller.";
  py::register_exception<NonFiniteTorque>(m, "NonFiniteTorque", PyExc_FloatingPointError);

  py::class_<RobotModel>(m, "RobotModel")
      .def_readonly("nv", &RobotModel::nv)
      .def_readonly("nq_full", &RobotModel::nq_full)
      .def_readonly("name", &RobotModel::name);
  // MuJoCo's conversion, for the Python side's messages and models: the same bits as the
  // compiled run's poses, without importing MuJoCo's Python package (0.5 s a node start).
  m.def(
      "quaternion_wxyz",
      [](py::array_t<double, py::array::c_style | py::array::forcecast> R) {
        if (R.ndim() != 2 || R.shape(0) != 3 || R.shape(1) != 3) {
          throw std::invalid_argument("quaternion_wxyz: expected a (3, 3) rotation matrix");
        }
        py::array_t<double> quat(4);
        mju_mat2Quat(quat.mutable_data(), R.data());
        return quat;
      },
      "(4,) unit quaternion (w, x, y, z) of a rotation matrix (3, 3), mju_mat2Quat's");
  m.def("robot_model", &robot_model);

  py::class_<RobotData>(m, "RobotData")
      .def_property_readonly("g", [](const RobotData& d) { return d.terms.g; })
      .def_property_readonly("M", [](const RobotData& d) { return d.terms.M; })
      .def_property_readonly("h", [](const RobotData& d) { return d.terms.h; })
      .def_property_readonly("c", [](const RobotData& d) { return d.terms.c; })
      .def_property_readonly("oMee", [](const RobotData& d) { return d.terms.oMee; })
      .def_property_readonly("J", [](const RobotData& d) { return d.terms.J; })
      .def_property_readonly("Jdot_v", [](const RobotData& d) { return d.terms.Jdot_v; })
      .def_readonly("q_full", &RobotData::q_full);
  m.def("robot_data", &make_robot_data);
  m.def("compute_terms", [](const RobotModel& model, RobotData& data, VecRef q, VecRef v) {
    compute_terms(model, data, q, v);
  });
  m.def("compute_gravity",
        [](const RobotModel& model, RobotData& data, VecRef q) { compute_gravity(model, data, q); });
  m.def("compute_kinematics",
        [](const RobotModel& model, RobotData& data, VecRef q) { compute_kinematics(model, data, q); });
  m.def(
      "inverse_kinematics",
      [](const RobotModel& model, RobotData& data, const Mat4& T_d, VecRef q0, VecRef lower,
         VecRef upper, int iterations, double damping, double tolerance_p, double tolerance_r,
         double step) {
        const IkResult r = inverse_kinematics(model, data, T_d, q0, lower, upper,
                                              {iterations, damping, tolerance_p, tolerance_r, step});
        return py::make_tuple(r.q, r.dp, r.dr);
      },
      "(q, position residual [m], rotation residual [rad]) of the damped least squares");

  py::class_<GainFilter>(m, "GainFilter")
      .def_readwrite("value", &GainFilter::value)
      .def_readwrite("target", &GainFilter::target)
      .def_readwrite("time_constant", &GainFilter::time_constant)
      .def_readwrite("settled", &GainFilter::settled)
      .def_readwrite("present", &GainFilter::present);
  py::class_<TorqueLimits>(m, "TorqueLimits")
      .def_readwrite("max_rate", &TorqueLimits::max_rate)
      .def_readwrite("prev", &TorqueLimits::prev)
      .def_readwrite("has_prev", &TorqueLimits::has_prev);

  py::class_<GravityLaw>(m, "GravityLaw").def_readwrite("limits", &GravityLaw::limits);
  py::class_<JointLaw>(m, "JointLaw")
      .def_readwrite("use_gravity_compensation", &JointLaw::use_gravity_compensation)
      .def_readwrite("stiffness", &JointLaw::stiffness)
      .def_readwrite("damping", &JointLaw::damping)
      .def_readwrite("limits", &JointLaw::limits);
  py::class_<PDBaselineLaw>(m, "PDBaselineLaw")
      .def_readwrite("use_gravity_compensation", &PDBaselineLaw::use_gravity_compensation)
      .def_readwrite("stiffness", &PDBaselineLaw::stiffness)
      .def_readwrite("damping", &PDBaselineLaw::damping)
      .def_readwrite("joint_damping", &PDBaselineLaw::joint_damping)
      .def_readwrite("limits", &PDBaselineLaw::limits)
      .def_readonly("e", &PDBaselineLaw::e);
  py::class_<ImpedanceLaw>(m, "ImpedanceLaw")
      .def_readwrite("stiffness", &ImpedanceLaw::stiffness)
      .def_readwrite("damping", &ImpedanceLaw::damping)
      .def_readwrite("damping_ratio", &ImpedanceLaw::damping_ratio)
      .def_readwrite("inertia", &ImpedanceLaw::inertia)
      .def_readwrite("nullspace_stiffness", &ImpedanceLaw::nullspace_stiffness)
      .def_readwrite("nullspace_damping", &ImpedanceLaw::nullspace_damping)
      .def_readwrite("stiffness_negative", &ImpedanceLaw::stiffness_negative)
      .def_readwrite("damping_negative", &ImpedanceLaw::damping_negative)
      .def_readwrite("use_ratio", &ImpedanceLaw::use_ratio)
      .def_readwrite("shaped", &ImpedanceLaw::shaped)
      .def_readwrite("modal", &ImpedanceLaw::modal)
      .def_readwrite("use_gravity_compensation", &ImpedanceLaw::use_gravity_compensation)
      .def_readwrite("use_feedforward", &ImpedanceLaw::use_feedforward)
      .def_readwrite("max_task_inertia", &ImpedanceLaw::max_task_inertia)
      .def_readwrite("q_null", &ImpedanceLaw::q_null)
      .def_readwrite("limits", &ImpedanceLaw::limits)
      .def_readonly("F", &ImpedanceLaw::F)
      .def_readonly("Lambda", &ImpedanceLaw::Lambda)
      .def_readonly("ne", &ImpedanceLaw::ne)
      .def_readonly("ne_dot", &ImpedanceLaw::ne_dot)
      .def_readonly("D", &ImpedanceLaw::D)
      .def_readonly("modal_D", &ImpedanceLaw::modal_D)
      .def_readonly("capped", &ImpedanceLaw::capped);
  m.def("refresh_impedance", &refresh_impedance);

  py::enum_<Mode>(m, "Mode")
      .value("gravity", Mode::gravity)
      .value("joint_pd", Mode::joint_pd)
      .value("computed_torque", Mode::computed_torque)
      .value("impedance", Mode::impedance)
      .value("pd_baseline", Mode::pd_baseline);
  py::enum_<TrajectoryKind>(m, "TrajectoryKind")
      .value("hold", TrajectoryKind::hold)
      .value("line", TrajectoryKind::line)
      .value("circle", TrajectoryKind::circle);
  py::class_<TrajectorySpec>(m, "TrajectorySpec")
      .def_readwrite("kind", &TrajectorySpec::kind)
      .def_readwrite("direction", &TrajectorySpec::direction)
      .def_readwrite("normal", &TrajectorySpec::normal)
      .def_readwrite("extent", &TrajectorySpec::extent)
      .def_readwrite("speed", &TrajectorySpec::speed)
      .def_readwrite("accel", &TrajectorySpec::accel)
      .def_readwrite("radius", &TrajectorySpec::radius)
      .def_readwrite("loops", &TrajectorySpec::loops);

  py::class_<Controller>(m, "Controller")
      .def_readwrite("mode", &Controller::mode)
      .def_readwrite("gravity", &Controller::gravity)
      .def_readwrite("joint_pd", &Controller::joint_pd)
      .def_readwrite("computed_torque", &Controller::computed_torque)
      .def_readwrite("impedance", &Controller::impedance)
      .def_readwrite("pd_baseline", &Controller::pd_baseline)
      .def_readwrite("trajectory_spec", &Controller::trajectory_spec)
      .def_readwrite("trajectory_delay", &Controller::trajectory_delay)
      .def_readwrite("use_measured_wrench", &Controller::use_measured_wrench)
      .def_readwrite("has_trajectory", &Controller::has_trajectory)
      .def_readwrite("has_t0", &Controller::has_t0)
      .def_readwrite("has_target", &Controller::has_target)
      .def_readwrite("has_joint_hold", &Controller::has_joint_hold)
      .def_readwrite("has_F_ext", &Controller::has_F_ext)
      .def_readwrite("F_ext", &Controller::F_ext)
      .def_readwrite("has_servo_cf", &Controller::has_servo_cf)
      .def_readwrite("servo_cf", &Controller::servo_cf)
      .def_property_readonly("oMd", [](const Controller& c) { return c.target.oMd; })
      .def_property_readonly("v_d", [](const Controller& c) { return c.target.v_d; })
      .def_property_readonly("a_d", [](const Controller& c) { return c.target.a_d; })
      .def_readonly("data", &Controller::data)
      .def("servo_cp", &servo_cp)
      .def("update", [](Controller& c, double t, VecRef q, VecRef v, double dt) {
        update_controller(c, t, q, v, dt);
        // A new array each period (callers keep the torques), copied straight from tau.
        return py::array_t<double>(c.tau.size(), c.tau.data());
      });
  m.def("controller", &make_controller);
  m.def("time_controller_periods", &time_controller_periods,
        py::call_guard<py::gil_scoped_release>());

  py::class_<WorldLayout>(m, "WorldLayout");
  m.def("world_layout", &world_layout);
  py::class_<WorldState>(m, "WorldState")
      .def(py::init<>())
      .def_readwrite("steps", &WorldState::steps)
      .def_readwrite("wrench", &WorldState::wrench)
      .def_readwrite("wrench_on", &WorldState::wrench_on)
      .def_readwrite("force_w", &WorldState::force_w)
      .def_readwrite("torque_w", &WorldState::torque_w)
      .def_readwrite("has_cf", &WorldState::has_cf)
      .def_readwrite("cf_w", &WorldState::cf_w);

  py::class_<MessageTemplate>(m, "MessageTemplate")
      .def_readonly("channel", &MessageTemplate::channel)
      .def_readonly("sequence", &MessageTemplate::sequence);
  m.def("message_template", &message_template);
  py::class_<Run>(m, "Run")
      .def(py::init<>())
      .def("set_topics",
           [](Run& r, const MessageTemplate& cp, const MessageTemplate& cv, const MessageTemplate& cf,
              const std::vector<MessageTemplate>& objects, const MessageTemplate& js,
              const MessageTemplate& jf, const MessageTemplate& setpoint,
              const MessageTemplate& wrench) {
             r.topics = RunTopics{StateTopics{cp, cv, cf, js, objects}, jf, setpoint, wrench};
           })
      .def("topics",
           [](const Run& r) {
             const StateTopics& state = r.topics.state;
             std::vector<const MessageTemplate*> out = {&state.measured_cp, &state.measured_cv,
                                                        &state.measured_cf};
             for (const auto& t : state.objects) out.push_back(&t);
             for (const auto* t : {&state.measured_js, &r.topics.servo_jf, &r.topics.setpoint_cp,
                                   &r.topics.applied_wrench}) {
               out.push_back(t);
             }
             std::vector<std::pair<int, std::uint32_t>> counts;
             for (const auto* t : out) counts.emplace_back(t->channel, t->sequence);
             return counts;
           })
      .def("add_push",
           [](Run& r, long long at_ns, const Vec6& wrench) { r.pushes.push_back({at_ns, wrench}); })
      .def("set_waypoints",
           [](Run& r, const std::vector<Vec3>& offsets, double band, double delay, long long left) {
             r.waypoints.active = true;
             r.waypoints.offsets = offsets;
             r.waypoints.band = band;
             r.waypoints.delay = delay;
             r.waypoints.left = left;
           })
      .def("set_frames",
           [](Run& r, const std::vector<int>& body, const std::vector<int>& parent,
              const std::vector<Vec3>& offset, py::bytes bytes,
              const std::vector<std::pair<int, int>>& offsets, int channel, std::uint32_t sequence,
              long long period_ns, long long next_ns) {
             const std::string raw = bytes;
             r.frames = LinkFrames{true, body, parent, offset, {raw.begin(), raw.end()}, offsets,
                                   channel, sequence, period_ns, next_ns};
           })
      .def_property_readonly("frames_sequence", [](const Run& r) { return r.frames.sequence; })
      .def_readwrite("end_ns", &Run::end_ns)
      .def_readwrite("nominal_dt", &Run::nominal_dt)
      .def("take_records", [](Run& r) { return take_records(r.recording); });

  // One world's period as the teleoperation run steps it (experiments.teleop_recording):
  // its state recorded, the caller's answer, its step.
  py::class_<Recording>(m, "Recording")
      .def(py::init<>())
      .def("__len__", [](const Recording& r) { return r.channel.size(); })
      .def("take_records", &take_records);
  py::class_<StateTopics>(m, "StateTopics")
      .def(py::init([](const MessageTemplate& cp, const MessageTemplate& cv,
                       const MessageTemplate& cf, const std::vector<MessageTemplate>& objects,
                       const MessageTemplate& js) {
        return StateTopics{cp, cv, cf, js, objects};
      }));
  py::class_<MeasuredState>(m, "MeasuredState")
      .def(py::init<>())
      // copies: the next period's record rewrites these while the caller may keep them
      .def_property_readonly("oMtip", [](const MeasuredState& x) -> Mat4 { return x.oMtip; })
      .def_property_readonly("cv", [](const MeasuredState& x) -> Vec6 { return x.cv; })
      .def_property_readonly("cf", [](const MeasuredState& x) -> Vec6 { return x.cf; })
      .def_property_readonly("q", [](const MeasuredState& x) -> Vec { return x.q; })
      .def_property_readonly("v", [](const MeasuredState& x) -> Vec { return x.v; });
  m.def("record_state", &record_state);
  py::class_<JointStateReader>(m, "JointStateReader")
      .def(py::init([](int n, const std::string& required, const Vec& effort_limit) {
             JointStateReader r;
             r.n = n;
             for (const char c : required) {
               const auto at = std::string("pve").find(c);
               if (at == std::string::npos) {
                 throw std::invalid_argument("required: letters of 'pve', got " + required);
               }
               r.required[at] = true;
             }
             r.effort_limit = effort_limit;
             return r;
           }),
           py::arg("n"), py::arg("required"), py::arg("effort_limit") = Vec())
      .def(
          "learn",
          [](JointStateReader& r, const py::bytes& data,
             const std::optional<Eigen::VectorXi>& order) {
            const auto [buf, size] = buffer_of(data);
            return learn_joint_state(r, buf, size, order.value_or(Eigen::VectorXi()));
          },
          py::arg("data"), py::arg("order") = py::none())
      .def("read", [](const JointStateReader& r, const py::bytes& data) -> py::object {
        const auto [buf, size] = buffer_of(data);
        JointStateRead out;
        if (!read_joint_state(r, buf, size, out)) {
          return py::none();
        }
        return py::make_tuple(out.stamp_ns, out.position, out.velocity, out.effort);
      });
  m.def("record_message",
        [](Recording& out, MessageTemplate& t, long long log_ns, long long stamp_ns,
           VecRef values) {
          record_message(out, t, log_ns, stamp_ns, values.data(), static_cast<int>(values.size()));
        });
  m.def("record_pose", &record_pose);
  m.def("step_world", &step_world);
  m.def("set_applied_wrench", &set_applied_wrench);

  py::enum_<RunStatus>(m, "RunStatus")
      .value("paused", RunStatus::paused)
      .value("done", RunStatus::done)
      .value("unstable", RunStatus::unstable);
  m.def("run_periods", &run_periods, py::call_guard<py::gil_scoped_release>());
}
