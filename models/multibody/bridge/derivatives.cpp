#include <pinocchio/algorithm/aba-derivatives.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include "bridge.hpp"

namespace crocas_bridge {

std::vector<casadi::Function> derivative_functions(const ADModel& model) {
  ADData data(model);
  SX q = SX::sym("q", model.nq), v = SX::sym("v", model.nv), u = SX::sym("tau", model.nv), a = SX::sym("a", model.nv);
  std::vector<casadi::Function> out;
  // Tangent-space derivatives of the forward dynamics: da/dq (nv x nv), da/dv, da/dtau = M^-1.
  pinocchio::computeABADerivatives(model, data, to_eigen(q), to_eigen(v), to_eigen(u));
  MatrixAD Minv = symmetrize_upper(data.Minv);
  out.push_back(casadi::Function("aba_derivatives", {q, v, u},
                                 {to_sx(data.ddq), to_sx(data.ddq_dq), to_sx(data.ddq_dv), to_sx(Minv)},
                                 {"q", "v", "tau"}, {"a", "da_dq", "da_dv", "da_dtau"}));
  pinocchio::computeRNEADerivatives(model, data, to_eigen(q), to_eigen(v), to_eigen(a));
  MatrixAD M = symmetrize_upper(data.M);
  // computeRNEADerivatives leaves data.tau untouched in some versions: evaluate it explicitly.
  ADData data2(model);
  pinocchio::rnea(model, data2, to_eigen(q), to_eigen(v), to_eigen(a));
  out.push_back(casadi::Function("rnea_derivatives", {q, v, a},
                                 {to_sx(data2.tau), to_sx(data.dtau_dq), to_sx(data.dtau_dv), to_sx(M)},
                                 {"q", "v", "a"}, {"tau", "dtau_dq", "dtau_dv", "dtau_da"}));
  return out;
}

}  // namespace crocas_bridge
