#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include "bridge.hpp"

namespace crocas_bridge {

std::vector<casadi::Function> kinematics_functions(const ADModel& model) {
  ADData data(model);
  SX q = SX::sym("q", model.nq), v = SX::sym("v", model.nv), dq = SX::sym("dq", model.nv), q1 = SX::sym("q1", model.nq);
  std::vector<casadi::Function> out;
  // Placements oMi of every joint (translation 3 + column-major rotation 9) and the spatial
  // velocity of every joint in its local frame (linear 3 + angular 3); joint 0 is the universe.
  pinocchio::forwardKinematics(model, data, to_eigen(q), to_eigen(v));
  const int nj = model.njoints;
  SX pos(3, nj), rot(9, nj), vel(6, nj);
  for (int i = 0; i < nj; ++i) {
    pos(casadi::Slice(), i) = to_sx(data.oMi[i].translation());
    Eigen::Matrix<SX, 3, 3> R = data.oMi[i].rotation();
    rot(casadi::Slice(), i) = SX::reshape(to_sx(R), 9, 1);
    vel(casadi::Slice(0, 3), i) = to_sx(data.v[i].linear());
    vel(casadi::Slice(3, 6), i) = to_sx(data.v[i].angular());
  }
  out.push_back(casadi::Function("joint_kinematics", {q, v}, {pos, rot, vel}, {"q", "v"}, {"translation", "rotation", "velocity"}));
  // Spatial acceleration of every joint in its local frame (linear 3 + angular 3) for a given
  // joint acceleration a: with a = 0 it is the drift J'v that contact models need.
  {
    ADData data_a(model);
    SX a = SX::sym("a", model.nv);
    pinocchio::forwardKinematics(model, data_a, to_eigen(q), to_eigen(v), to_eigen(a));
    SX acc(6, nj);
    for (int i = 0; i < nj; ++i) {
      acc(casadi::Slice(0, 3), i) = to_sx(data_a.a[i].linear());
      acc(casadi::Slice(3, 6), i) = to_sx(data_a.a[i].angular());
    }
    out.push_back(casadi::Function("joint_acceleration", {q, v, a}, {acc}, {"q", "v", "a"}, {"acceleration"}));
  }
  VectorAD qn(model.nq), d(model.nv);
  pinocchio::integrate(model, to_eigen(q), to_eigen(dq), qn);
  out.push_back(casadi::Function("integrate", {q, dq}, {to_sx(qn)}, {"q", "dq"}, {"q_next"}));
  pinocchio::difference(model, to_eigen(q), to_eigen(q1), d);
  out.push_back(casadi::Function("difference", {q, q1}, {to_sx(d)}, {"q0", "q1"}, {"dq"}));
  return out;
}

}  // namespace crocas_bridge
