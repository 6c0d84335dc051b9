// Rigid-body inversion, the baseline of every comparison.
//
// Elastic coordinates frozen (q = T q_r, problems/model.hpp RigidModel), the rigid arm is fully
// actuated (dim q_r = dim u). At each grid time:
//   1. inverse kinematics  y_sel(T q_r) = y_d(t)  by damped Newton, warm-started from the previous
//      sample (so the branch — e.g. elbow up/down — is the one of the model's initial pose);
//   2. velocities  J v_r = ẏ_d,  accelerations  J a_r = ÿ_d − y''[v_r, v_r]  (J = ∂y_sel/∂q_r;
//      the second directional derivative comes from nested dual numbers);
//   3. inputs from the projected equations of motion  Tᵀ r(T q_r, T v_r, T a_r, u) = 0.
// A path point out of reach or a singular configuration is rejected with the time and the reason.
#pragma once

#include <memory>

#include "problems/path.hpp"
#include "problems/request.hpp"
#include "solvers/inversion/method.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/simulation/control.hpp"

namespace flexinv {

struct RigidPoint {
  Vec q_r, v_r, a_r, u;
};

class RigidInverse {
 public:
  RigidInverse(std::shared_ptr<const Model> model, std::vector<int> outputs,
               std::shared_ptr<const Path> path);
  const RigidModel& rigid() const { return rigid_; }
  /// The inverse at time t, Newton started from the rigid configuration `guess`.
  RigidPoint at(double t, const Vec& guess) const;

 private:
  std::shared_ptr<const Model> model_;
  RigidModel rigid_;
  std::vector<int> out_;
  std::shared_ptr<const Path> path_;
};

/// `method: rigid`: the pointwise inverse at every sample of the grid, replayed on the rigid
/// model with the exact (continuous) inverse as its input.
class RigidMethod final : public Method {
 public:
  std::string name() const override { return "rigid"; }
  std::string description() const override {
    return "rigid-body inversion, elastic coordinates frozen: the baseline of every comparison";
  }
  std::vector<MethodLimit> limits() const override;
  InversionResult solve(const Request& req, const MethodOptions& options,
                        const SolveControl& control) const override;
};

}  // namespace flexinv
