// crocas_bridge MODEL_FILE OUT_DIR
//
// MODEL_FILE is the plain-text description written by crocas.models.bridge (no Pinocchio
// serialisation, so no dependency on its archive format or on libboost_serialization):
//
//   crocas-model 1
//   gravity gx gy gz
//   joints N
//   <type> <parent> <ax ay az> <R00..R22 (row-major)> <px py pz> <mass> <cx cy cz> <I00..I22>   (N lines)
//   armature <nv values>
//
// The model is rebuilt with ModelTpl::addJoint / appendBodyToJoint, cast to casadi::SX, and every
// casadi::Function built by the translation units is saved to OUT_DIR/<name>.casadi.
#include <fstream>
#include <iostream>
#include <stdexcept>

#include "bridge.hpp"

namespace {

using namespace crocas_bridge;

template <typename JointModel>
pinocchio::JointIndex add(Model& model, pinocchio::JointIndex parent, const JointModel& joint, const pinocchio::SE3& placement,
                          const std::string& name) {
  return model.addJoint(parent, joint, placement, name);
}

pinocchio::JointIndex add_joint(Model& model, const std::string& type, pinocchio::JointIndex parent, const Eigen::Vector3d& axis,
                                const pinocchio::SE3& placement, const std::string& name) {
  using namespace pinocchio;
  if (type == "RX") return add(model, parent, JointModelRX(), placement, name);
  if (type == "RY") return add(model, parent, JointModelRY(), placement, name);
  if (type == "RZ") return add(model, parent, JointModelRZ(), placement, name);
  if (type == "RUA") return add(model, parent, JointModelRevoluteUnaligned(axis), placement, name);
  if (type == "RUBX") return add(model, parent, JointModelRUBX(), placement, name);
  if (type == "RUBY") return add(model, parent, JointModelRUBY(), placement, name);
  if (type == "RUBZ") return add(model, parent, JointModelRUBZ(), placement, name);
  if (type == "RUBUA") return add(model, parent, JointModelRevoluteUnboundedUnaligned(axis), placement, name);
  if (type == "PX") return add(model, parent, JointModelPX(), placement, name);
  if (type == "PY") return add(model, parent, JointModelPY(), placement, name);
  if (type == "PZ") return add(model, parent, JointModelPZ(), placement, name);
  if (type == "PUA") return add(model, parent, JointModelPrismaticUnaligned(axis), placement, name);
  if (type == "FF") return add(model, parent, JointModelFreeFlyer(), placement, name);
  if (type == "SPH") return add(model, parent, JointModelSpherical(), placement, name);
  if (type == "PLANAR") return add(model, parent, JointModelPlanar(), placement, name);
  throw std::runtime_error("unsupported joint type " + type);
}

Model read_model(std::istream& in) {
  std::string word;
  int version = 0;
  in >> word >> version;
  if (word != "crocas-model" || version != 1) throw std::runtime_error("not a crocas-model 1 file");
  Model model;
  Eigen::Vector3d g;
  in >> word >> g[0] >> g[1] >> g[2];
  model.gravity.linear(g);
  int njoints = 0;
  in >> word >> njoints;
  for (int i = 0; i < njoints; ++i) {
    std::string type;
    unsigned long parent;
    Eigen::Vector3d axis, p, c;
    Eigen::Matrix3d R, I;
    double mass;
    in >> type >> parent >> axis[0] >> axis[1] >> axis[2];
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) in >> R(r, k);
    in >> p[0] >> p[1] >> p[2] >> mass >> c[0] >> c[1] >> c[2];
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) in >> I(r, k);
    if (!in) throw std::runtime_error("truncated joint line " + std::to_string(i + 1));
    const pinocchio::JointIndex id = add_joint(model, type, parent, axis, pinocchio::SE3(R, p), "joint_" + std::to_string(i + 1));
    model.appendBodyToJoint(id, pinocchio::Inertia(mass, c, pinocchio::Symmetric3(I)), pinocchio::SE3::Identity());
  }
  in >> word;
  for (int k = 0; k < model.nv; ++k) in >> model.armature[k];
  if (!in || word != "armature") throw std::runtime_error("missing or truncated armature line");
  return model;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 2 && std::string(argv[1]) == "--version") {
    std::cout << "casadi " << casadi::CasadiMeta::version() << " pinocchio " << PINOCCHIO_VERSION << std::endl;
    return 0;
  }
  if (argc != 3) {
    std::cerr << "usage: crocas_bridge MODEL_FILE OUT_DIR" << std::endl;
    return 2;
  }
  Model model;
  try {
    std::ifstream in(argv[1]);
    model = read_model(in);
  } catch (const std::exception& e) {
    std::cerr << "cannot read the model: " << e.what() << std::endl;
    return 3;
  }
  const ADModel ad_model = model.cast<SX>();
  for (auto build : {dynamics_functions, derivative_functions, kinematics_functions}) {
    for (const casadi::Function& f : build(ad_model)) {
      if (f.has_free()) {
        std::cerr << f.name() << " has free symbols" << std::endl;
        return 4;
      }
      f.save(std::string(argv[2]) + "/" + f.name() + ".casadi");
    }
  }
  return 0;
}
