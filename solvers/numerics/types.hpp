// The dense vector and matrix types of the numerics layer (the same aliases as problems/model.hpp:
// a numerics header needs no model header for them).
#pragma once

#include <Eigen/Core>

namespace flexinv {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

}  // namespace flexinv
