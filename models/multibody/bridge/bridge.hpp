// crocas Pinocchio–CasADi bridge: Pinocchio's templated algorithms instantiated on casadi::SX.
// Each translation unit builds some expression graphs and returns them as casadi::Functions.
#pragma once
#include <string>
#include <vector>

#include <casadi/casadi.hpp>
#include <pinocchio/autodiff/casadi.hpp>
#include <pinocchio/multibody.hpp>

namespace crocas_bridge {

typedef casadi::SX SX;
typedef pinocchio::ModelTpl<double> Model;
typedef pinocchio::ModelTpl<SX> ADModel;
typedef pinocchio::DataTpl<SX> ADData;
typedef Eigen::Matrix<SX, Eigen::Dynamic, 1> VectorAD;
typedef Eigen::Matrix<SX, Eigen::Dynamic, Eigen::Dynamic> MatrixAD;

// Eigen <-> casadi::SX conversions.
inline VectorAD to_eigen(const SX& x) {
  VectorAD out(x.size1());
  pinocchio::casadi::copy(x, out);
  return out;
}
template <typename Derived>
inline SX to_sx(const Eigen::MatrixBase<Derived>& m) {
  SX out(m.rows(), m.cols());
  pinocchio::casadi::copy(m, out);
  return out;
}
// Pinocchio fills only the upper triangle of M, Minv and ddq_dtau.
inline MatrixAD symmetrize_upper(const MatrixAD& m) {
  MatrixAD out = m;
  out.template triangularView<Eigen::StrictlyLower>() = m.transpose().template triangularView<Eigen::StrictlyLower>();
  return out;
}

std::vector<casadi::Function> dynamics_functions(const ADModel& model);     // aba, rnea, crba, minverse, gravity
std::vector<casadi::Function> derivative_functions(const ADModel& model);   // aba/rnea derivatives
std::vector<casadi::Function> kinematics_functions(const ADModel& model);   // joint kinematics and accelerations, integrate, difference

}  // namespace crocas_bridge
