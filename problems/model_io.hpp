// Model files (YAML): loading and validation. Schemas are documented in docs/models.md; every
// rejection names the file, the field, the value and what was expected.
#pragma once

#include <memory>
#include <string>

#include "problems/effects.hpp"
#include "problems/model.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

/// Builds a model from a parsed YAML map (`type:` selects the model).
std::shared_ptr<Model> load_model(const Field& root);
/// Reads and builds a model file.
std::shared_ptr<Model> load_model_file(const std::string& path);
/// Builds a model from YAML text; `origin` names it in messages.
std::shared_ptr<Model> load_model_text(const std::string& text, const std::string& origin);

/// The model file `root` with `add` appended to its `effects:` list and the parameters `set`
/// (by name, Model::parameters of `model`) written at their places, as YAML text with 10
/// significant digits (what `flexinv diagnose --apply` writes). A non-empty `existing` replaces
/// the file's own effects (the same effects, refitted).
std::string model_file_with(const YAML::Node& root, const Model& model,
                            const std::vector<EffectSpec>& add,
                            const std::vector<std::pair<std::string, double>>& set,
                            const std::vector<EffectSpec>& existing = {});

/// The model types this build knows.
const std::vector<std::string>& model_types();

}  // namespace flexinv
