#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include "bridge.hpp"

namespace crocas_bridge {

std::vector<casadi::Function> dynamics_functions(const ADModel& model) {
  ADData data(model);
  SX q = SX::sym("q", model.nq), v = SX::sym("v", model.nv), u = SX::sym("tau", model.nv), a = SX::sym("a", model.nv);
  std::vector<casadi::Function> out;
  pinocchio::aba(model, data, to_eigen(q), to_eigen(v), to_eigen(u));
  out.push_back(casadi::Function("aba", {q, v, u}, {to_sx(data.ddq)}, {"q", "v", "tau"}, {"a"}));
  pinocchio::rnea(model, data, to_eigen(q), to_eigen(v), to_eigen(a));
  out.push_back(casadi::Function("rnea", {q, v, a}, {to_sx(data.tau)}, {"q", "v", "a"}, {"tau"}));
  pinocchio::crba(model, data, to_eigen(q));
  MatrixAD M = symmetrize_upper(data.M);
  out.push_back(casadi::Function("crba", {q}, {to_sx(M)}, {"q"}, {"M"}));
  // M^-1 (symmetric): the contact and impulse dynamics' Schur complements J M^-1 J^T.
  pinocchio::computeMinverse(model, data, to_eigen(q));
  MatrixAD Minv = symmetrize_upper(data.Minv);
  out.push_back(casadi::Function("minverse", {q}, {to_sx(Minv)}, {"q"}, {"Minv"}));
  pinocchio::computeGeneralizedGravity(model, data, to_eigen(q));
  out.push_back(casadi::Function("gravity", {q}, {to_sx(data.g)}, {"q"}, {"g"}));
  return out;
}

}  // namespace crocas_bridge
