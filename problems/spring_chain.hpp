// Mass–spring–damper chain: the standard flat benchmark.
//
// State layout: q = [x_1 … x_n] positions of the masses [m], v = q̇. A force F acts on mass 1;
// springs k_i and dampers c_i join mass i and mass i+1 (i = 1..n−1):
//
//     m_1 ẍ_1 = F + k_1 (x_2 − x_1) + c_1 (ẋ_2 − ẋ_1)
//     m_i ẍ_i = k_{i−1}(x_{i−1} − x_i) + k_i (x_{i+1} − x_i) + (same with c, ẋ)
//     m_n ẍ_n = k_{n−1}(x_{n−1} − x_n) + c_{n−1}(ẋ_{n−1} − ẋ_n)
//
// With output y = x_n the system is flat: every x_i and F follow from y and its derivatives up to
// order 2n (undamped) — the closed-form inverse the `dae` tests compare with.
// Sensors: position, velocity, acceleration of mass `mass` (1-based in files).
#pragma once

#include "problems/model.hpp"

namespace flexinv {

struct SpringChainParams {
  std::vector<double> masses;   ///< [kg]
  std::vector<double> springs;  ///< n−1 stiffnesses [N/m]
  std::vector<double> dampers;  ///< n−1 damping coefficients [N s/m] (zeros if absent)
  std::string name = "spring_chain";
  std::string input = "F";
  std::vector<Sensor> sensors;
};

class SpringChain : public ModelT<SpringChain> {
 public:
  explicit SpringChain(SpringChainParams p);
  const SpringChainParams& params() const { return p_; }
  const Mat& M() const { return M_; }
  const Mat& D() const { return D_; }
  const Mat& K() const { return K_; }

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  /// masses[i], springs[i], dampers[i] (not searched by the diagnosis).
  std::vector<ModelParameter> parameters() const override;
  std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const override;

  bool is_linear() const override { return true; }
  Mat mass_matrix(const Vec&) const override { return M_; }
  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;

 private:
  SpringChainParams p_;
  Mat M_, D_, K_;
};

}  // namespace flexinv
