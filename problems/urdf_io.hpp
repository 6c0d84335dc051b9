// `type: spatial_arm` model files (problems/urdf_io.cpp): the chain and inertias from a URDF
// (urdfdom), joint roles and sensors from the YAML; schema in docs/models.md, *spatial_arm*.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "problems/model.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

/// Builds the spatial arm of a `type: spatial_arm` model file; every rejection names the file,
/// the field or the URDF element, and what was expected.
std::shared_ptr<Model> load_spatial_arm(const Field& root);

/// A request's model text with its URDF file read into it (`urdf_xml:`), as a `samples` path's
/// CSV is: the request then means the same wherever it is parsed (a server, the store) and its
/// hash covers the URDF. Relative to `dir` (the model file's directory, or the request's for an
/// inline model), in it or below it. Other models are returned unchanged.
std::string embed_urdf(const std::string& model_yaml, const std::string& origin,
                       const std::filesystem::path& dir);

}  // namespace flexinv
