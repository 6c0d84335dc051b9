// Model files (YAML): loading and validation. Schemas are documented in docs/models.md; every
// rejection names the file, the field, the value and what was expected.
#pragma once

#include <memory>
#include <string>

#include "problems/model.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

/// Builds a model from a parsed YAML map (`type:` selects the model).
std::shared_ptr<Model> load_model(const Field& root);
/// Reads and builds a model file.
std::shared_ptr<Model> load_model_file(const std::string& path);
/// Builds a model from YAML text; `origin` names it in messages.
std::shared_ptr<Model> load_model_text(const std::string& text, const std::string& origin);

/// The model types this build knows.
const std::vector<std::string>& model_types();

}  // namespace flexinv
