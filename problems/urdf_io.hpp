// `type: spatial_arm` model files (problems/urdf_io.cpp): the chain and inertias from a URDF
// (urdfdom), joint roles and sensors from the YAML; schema in docs/models.md, *spatial_arm*.
#pragma once

#include <memory>

#include "problems/model.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

/// Builds the spatial arm of a `type: spatial_arm` model file; every rejection names the file,
/// the field or the URDF element, and what was expected.
std::shared_ptr<Model> load_spatial_arm(const Field& root);

}  // namespace flexinv
