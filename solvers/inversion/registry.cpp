// The method registry: one line per method (docs/architecture.md, "adding a method").
#include <memory>

#include "solvers/inversion/method.hpp"
#include "solvers/inversion/method_bvp.hpp"
#include "solvers/inversion/method_dae.hpp"
#include "solvers/inversion/method_optimal.hpp"
#include "solvers/inversion/method_rigid.hpp"

namespace flexinv {

const std::vector<const Method*>& methods() {
  static const std::vector<std::unique_ptr<const Method>> owned = [] {
    std::vector<std::unique_ptr<const Method>> m;
    m.push_back(std::make_unique<RigidMethod>());
    m.push_back(std::make_unique<DaeMethod>());
    m.push_back(std::make_unique<BvpMethod>());
    m.push_back(std::make_unique<OptimalMethod>());
    return m;
  }();
  static const std::vector<const Method*> all = [] {
    std::vector<const Method*> v;
    for (const auto& m : owned) v.push_back(m.get());
    return v;
  }();
  return all;
}

}  // namespace flexinv
