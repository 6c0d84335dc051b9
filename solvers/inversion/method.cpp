#include "solvers/inversion/method.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

namespace {
// Peak memory per sample in trajectory rows (t, inputs, coordinates, velocities, sensors).
// Measured (peak RSS of `flexinv solve -o` minus the process's own, TEMSRAD link, 200 001
// samples): rigid 2.0, dae 2.5, bvp 3.4 rows; the service adds the reply message and its
// serialisation (~2 rows). 12 leaves room for the collocation of nonlinear bvp models, which
// was not measured.
constexpr double kRowCopies = 12;
}  // namespace

double MethodOptions::number(const std::string& name) const {
  const auto it = values_.find(name);
  if (it == values_.end()) throw std::logic_error("method option '" + name + "' is not declared");
  return it->second;
}

const std::vector<NamedBound>& MethodOptions::bounds(const std::string& name) const {
  const auto it = bounds_.find(name);
  if (it == bounds_.end())
    throw std::logic_error("method option '" + name + "' is not a declared sensor_bounds");
  return it->second;
}

const std::string& MethodOptions::word(const std::string& name) const {
  const auto it = words_.find(name);
  if (it == words_.end())
    throw std::logic_error("method option '" + name + "' is not a declared choice");
  return it->second;
}

const Method* find_method(const std::string& name) {
  for (const Method* m : methods())
    if (m->name() == name) return m;
  return nullptr;
}

MethodOptions default_options(const Method& m) {
  MethodOptions out;
  for (const MethodOption& o : m.options())
    if (o.kind == MethodOption::Kind::sensor_bounds)
      out.set_bounds(o.name, {});
    else if (o.kind == MethodOption::Kind::choice)
      out.set_word(o.name, o.choices.at(0));
    else
      out.set(o.name, o.fallback);
  return out;
}

std::string method_names_text() {
  std::string s;
  const auto& all = methods();
  for (size_t i = 0; i < all.size(); ++i)
    s += (i == 0 ? "" : i + 1 == all.size() ? " or " : ", ") + all[i]->name();
  return s;
}

namespace {

/// {sensor: b} (|y| <= b, b > 0) or {sensor: [lo, hi]} (lo < hi), sensors of the request's model.
std::vector<NamedBound> sensor_bounds_of(const Field& f, const Model& model) {
  if (!f.is_map())
    f.fail(
        "expected a map from sensor names to a bound b (|y| <= b) or [lo, hi], e.g. "
        "{eps_base: 2.0e-4}");
  std::vector<NamedBound> out;
  for (const auto& kv : f.node()) {
    if (!kv.first.IsScalar()) f.fail("keys must be sensor names");
    const std::string name = kv.first.as<std::string>();
    for (const NamedBound& seen : out)
      if (seen.name == name) f.fail("sensor " + name + " is bounded twice");
    const Field b = f[name];
    NamedBound nb;
    nb.name = name;
    nb.index = model.sensor_index(name);
    if (nb.index < 0) {
      std::string known;
      for (const Sensor& s : model.sensors()) known += (known.empty() ? "" : ", ") + s.name;
      b.fail("unknown sensor of model " + model.name() + " (it has " + known + ")");
    }
    const std::string unit = model.sensors()[nb.index].unit;
    if (b.is_sequence()) {
      const std::vector<double> v = b.numbers(unit);
      if (v.size() != 2 || !(v[0] < v[1]) || !std::isfinite(v[0]) || !std::isfinite(v[1]))
        b.fail("expected [lo, hi] with lo < hi, or one positive number b for |y| <= b");
      nb.lo = v[0], nb.hi = v[1];
    } else {
      nb.hi = b.positive(unit);
      nb.lo = -nb.hi;
    }
    out.push_back(nb);
  }
  return out;
}

MethodOptions checked_options(const Method& m, const Request& req) {
  const std::vector<MethodOption> declared = m.options();
  const Field block(req.method_options, req.origin, m.name());
  if (block.defined()) {
    if (declared.empty()) block.fail("method " + m.name() + " has no options");
    std::set<std::string> names;
    for (const MethodOption& o : declared) names.insert(o.name);
    block.only_keys(names);
  }
  MethodOptions out;
  for (const MethodOption& o : declared) {
    if (o.kind == MethodOption::Kind::sensor_bounds) {
      out.set_bounds(o.name, block.defined() && block.has(o.name)
                                 ? sensor_bounds_of(block[o.name], *req.model)
                                 : std::vector<NamedBound>{});
      continue;
    }
    if (o.kind == MethodOption::Kind::choice) {
      std::string w = o.choices.at(0);
      if (block.defined() && block.has(o.name)) {
        const Field f = block[o.name];
        w = f.text();
        if (std::find(o.choices.begin(), o.choices.end(), w) == o.choices.end()) {
          std::string allowed;
          for (size_t i = 0; i < o.choices.size(); ++i)
            allowed += (i == 0 ? "" : i + 1 == o.choices.size() ? " or " : ", ") + o.choices[i];
          f.fail("expected " + allowed);
        }
      }
      out.set_word(o.name, w);
      continue;
    }
    double x = o.fallback;
    if (block.defined() && block.has(o.name)) {
      const Field f = block[o.name];
      switch (o.kind) {
        case MethodOption::Kind::boolean:
          x = f.boolean() ? 1.0 : 0.0;
          break;
        case MethodOption::Kind::integer:
          x = f.integer_at_least(static_cast<int>(std::max(o.min, -2e9)));
          if (x > o.max) f.fail("must be a whole number <= " + std::to_string(long(o.max)));
          break;
        case MethodOption::Kind::number:
          x = f.in_range(o.min, o.max, o.unit);
          break;
        case MethodOption::Kind::sensor_bounds:
        case MethodOption::Kind::choice:
          break;
      }
    }
    out.set(o.name, x);
  }
  return out;
}

// The first effect of the model that has a property the method cannot invert.
void check_limits(const Method& m, const Request& req) {
  for (const MethodLimit& l : m.limits())
    for (const EffectSpec& e : req.model->effect_list())
      for (const EffectPropertyReason& p : effect_properties(e.type)) {
        if (p.property != l.property) continue;
        const std::string msg = req.origin + ": method = " + m.name() + ": the model's " + e.type +
                                (e.input.empty() ? "" : " on input " + e.input) + " " + p.why +
                                "; " + l.why + ": " + l.instead;
        if (l.infeasible) throw InfeasibleError(msg);
        throw InputError(msg);
      }
}

}  // namespace

double Method::bytes_per_sample(const Request& req) const {
  const Model& m = *req.model;
  const double row = 8.0 * (1 + m.nu() + 2 * m.nq() + m.ny());
  return kRowCopies * row;
}

CheckedMethod check_method(const Request& req) {
  const Method* m = find_method(req.method);
  if (!m)
    throw InputError(req.origin + ": method = " + req.method + ": unknown method (expected " +
                     method_names_text() + ")");
  CheckedMethod c{m, checked_options(*m, req)};
  check_limits(*m, req);
  check_memory(req.sample_count() * m->bytes_per_sample(req),
               "method " + m->name() + " on " + num_text(req.sample_count()) + " samples",
               req.origin, "lower sample_rate or the duration");
  return c;
}

}  // namespace flexinv
