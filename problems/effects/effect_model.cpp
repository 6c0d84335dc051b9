// EffectModel: a base model plus the components of its effects (problems/effects/effect.hpp).
#include <algorithm>
#include <map>

#include "problems/effects.hpp"
#include "problems/effects/effect.hpp"
#include "problems/errors.hpp"

namespace flexinv {

double EffectSpec::get(const std::string& name) const {
  for (const auto& [k, v] : parameters)
    if (k == name) return v;
  throw std::invalid_argument("effect " + type + " has no parameter " + name);
}

void EffectSpec::set(const std::string& name, double value) {
  for (auto& [k, v] : parameters)
    if (k == name) {
      v = value;
      return;
    }
  parameters.emplace_back(name, value);
}

// A component does nothing in the phases it does not implement.
#define FLEXINV_EFFECT_DEFINE_RESIDUAL(S)                         \
  void Effect::actuate(const S*, const S*, const S*, S*) const {} \
  void Effect::add_residual(const S*, const S*, const S*, const S*, const S*, S*) const {}
#define FLEXINV_EFFECT_DEFINE_OUTPUTS(S) \
  void Effect::add_outputs(const S*, const S*, const S*, S*) const {}
FLEXINV_RESIDUAL_SCALARS(FLEXINV_EFFECT_DEFINE_RESIDUAL)
FLEXINV_OUTPUT_SCALARS(FLEXINV_EFFECT_DEFINE_OUTPUTS)
#undef FLEXINV_EFFECT_DEFINE_RESIDUAL
#undef FLEXINV_EFFECT_DEFINE_OUTPUTS

int spec_input(const EffectSpec& spec, const Model& base) {
  return spec.input.empty() ? 0 : base.input_index(spec.input);
}

Vec input_column(const Model& model, int input) {
  Mat du;
  Vec a = Vec::Zero(model.nq()), u = Vec::Zero(model.nu());
  model.residual_jacobians(0.0, model.initial_q(), model.initial_v(), a, u, nullptr, nullptr,
                           nullptr, &du);
  return -du.col(input);
}

int actuated_coordinate(const Model& model, int input) {
  int j;
  input_column(model, input).cwiseAbs().maxCoeff(&j);
  return j;
}

EffectModel::EffectModel(std::shared_ptr<const Model> base, std::vector<EffectSpec> effects)
    : base_(std::move(base)), effects_(std::move(effects)) {
  const Model& B = *base_;
  name_ = B.name();
  type_ = B.type();
  coordinates_ = B.coordinates();
  coordinate_units_ = B.coordinate_units();
  inputs_ = B.inputs();
  input_units_ = B.input_units();
  sensors_ = B.sensors();
  // Components by stage; within a stage in the file's order.
  std::vector<size_t> order;
  for (size_t i = 0; i < effects_.size(); ++i) {
    const EffectType* type = find_effect_type(effects_[i].type);
    if (!type) throw std::invalid_argument("unknown effect type " + effects_[i].type);
    if (!type->on_input_signal()) order.push_back(i);
  }
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return find_effect_type(effects_[a].type)->stage() <
           find_effect_type(effects_[b].type)->stage();
  });
  bool linear = B.is_linear();
  std::map<std::string, int> numbered;
  for (size_t i : order) {
    const EffectSpec& e = effects_[i];
    auto c = find_effect_type(e.type)->bind(e, B, static_cast<int>(coordinates_.size()));
    for (const Effect::Coordinate& x : c->coordinates()) {
      coordinates_.push_back(x.numbered ? x.name + "_" + std::to_string(++numbered[x.name])
                                        : x.name);
      coordinate_units_.push_back(x.unit);
    }
    c->input_units(input_units_);
    linear = linear && c->linear();
    components_.push_back(std::move(c));
    component_spec_.push_back(i);
  }
  if (nq() > kMaxCoordinates) throw InputError("model " + name_ + ": too many coordinates");
  q0_ = Vec::Zero(nq());
  v0_ = Vec::Zero(nq());
  q0_.head(B.nq()) = B.initial_q();
  v0_.head(B.nq()) = B.initial_v();
  for (const auto& c : components_) c->initial_state(q0_, v0_);
  linear_ = linear;
}

EffectModel::~EffectModel() = default;

template <class S>
void EffectModel::residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const {
  residual_with<false>(t, q, v, a, u, r);
}

// The effects' terms are pointwise in (q, v, a, u), so along a motion they hold coefficient by
// coefficient and only the base model's part changes.
template <class J>
void EffectModel::residual_along_t(double t, const J* q, const J* v, const J* a, const J* u,
                                   J* r) const {
  residual_with<true>(t, q, v, a, u, r);
}

template <bool along, class S>
void EffectModel::residual_with(double t, const S* q, const S* v, const S* a, const S* u,
                                S* r) const {
  S ub[kMaxCoordinates];  // the base model's input, where an actuator effect takes over
  for (int k = 0; k < nu(); ++k) ub[k] = u[k];
  for (const auto& c : components_) c->actuate(q, v, u, ub);
  if constexpr (along)
    base_->residual_along(t, q, v, a, ub, r);
  else
    base_->residual(t, q, v, a, ub, r);
  for (const auto& c : components_) c->add_residual(q, v, a, u, ub, r);
}

template <class S>
void EffectModel::outputs_t(const S* q, const S* v, const S* a, S* y) const {
  base_->outputs(q, v, a, y);
  for (const auto& c : components_) c->add_outputs(q, v, a, y);
}

Mat EffectModel::mass_matrix(const Vec& q) const {
  Mat M = Mat::Zero(nq(), nq());
  const int nb = base_->nq();
  M.topLeftCorner(nb, nb) = base_->mass_matrix(q.head(nb));
  for (const auto& c : components_) c->add_mass(M);
  return M;
}

double EffectModel::kinetic_energy(const Vec& q, const Vec& v) const {
  const int nb = base_->nq();
  double T = base_->kinetic_energy(q.head(nb), v.head(nb));
  for (const auto& c : components_) T += c->kinetic_energy(q, v);
  return T;
}

double EffectModel::elastic_energy(const Vec& q) const {
  double V = base_->elastic_energy(q.head(base_->nq()));
  for (const auto& c : components_) V += c->elastic_energy(q);
  return V;
}

double EffectModel::potential_energy(const Vec& q) const {
  return base_->potential_energy(q.head(base_->nq())) + elastic_energy(q) -
         base_->elastic_energy(q.head(base_->nq()));
}

Mat EffectModel::rigid_embedding() const {
  Mat Tb = base_->rigid_embedding();
  Mat T = Mat::Zero(nq(), Tb.cols());
  T.topRows(base_->nq()) = Tb;
  for (const auto& c : components_) c->embed_rigid(T);
  return T;
}

std::shared_ptr<Model> EffectModel::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  // The base model with the new values, its effects bound anew (they may depend on them).
  return with_effects(base_->with_parameters(values), effect_list());
}

std::vector<ActuatorState> EffectModel::actuator_states() const {
  std::vector<ActuatorState> out;
  for (const auto& c : components_)
    if (auto s = c->actuator_state()) out.push_back(*s);
  // Charges before motors, as callers list them.
  std::stable_sort(out.begin(), out.end(),
                   [](const ActuatorState& a, const ActuatorState& b) { return a.kind < b.kind; });
  return out;
}

std::shared_ptr<const Model> EffectModel::without_backlash() const {
  std::vector<EffectSpec> kept;
  for (size_t i = 0; i < effects_.size(); ++i) {
    if (find_effect_type(effects_[i].type)->on_input_signal()) continue;
    bool gap = false;
    for (size_t c = 0; c < components_.size(); ++c) {
      const auto s = components_[c]->actuator_state();
      gap = gap || (component_spec_[c] == i && s && s->kind == ActuatorState::motor);
    }
    if (!gap) kept.push_back(effects_[i]);
  }
  // Attached too: the comparison reads the effect list (the exact Karnopp law of a friction).
  auto m = std::make_shared<EffectModel>(base_, kept);
  m->attach_effects(std::move(kept));
  return m;
}

std::vector<ActuatorState> actuator_states(const Model& model) {
  if (auto* em = dynamic_cast<const EffectModel*>(&model)) return em->actuator_states();
  return {};
}

const Model& bare_model(const Model& model) {
  if (auto* em = dynamic_cast<const EffectModel*>(&model)) return em->base();
  return model;
}

std::shared_ptr<Model> with_effects(std::shared_ptr<Model> base,
                                    const std::vector<EffectSpec>& effects) {
  std::shared_ptr<Model> m = base;
  for (const auto& e : effects) {
    const EffectType* type = find_effect_type(e.type);
    if (type && !type->on_input_signal()) {
      m = std::make_shared<EffectModel>(base, effects);
      break;
    }
  }
  m->attach_effects(effects);
  return m;
}

const std::vector<EffectSpec>& Model::effect_list() const {
  static const std::vector<EffectSpec> none;
  return effects_ ? *effects_ : none;
}

void Model::attach_effects(std::vector<EffectSpec> effects) {
  effects_ = std::make_shared<const std::vector<EffectSpec>>(std::move(effects));
}

#define FLEXINV_MODEL_CLASS EffectModel
#define FLEXINV_MODEL_HAS_ALONG
#include "problems/model_instantiate.inc"

}  // namespace flexinv
