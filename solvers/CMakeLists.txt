# Numerics: integrators, inversions, BVP and optimisation. Talks to models only through
# problems/model.hpp.
add_library(flexinv_solvers STATIC
  simulate.cpp trajectory.cpp summary_json.cpp replay.cpp rigid.cpp servo.cpp dae.cpp compare.cpp
  bvp.cpp stable_inversion.cpp validate.cpp diagnose.cpp
  inversion.cpp)
target_link_libraries(flexinv_solvers
  PUBLIC flexinv_problems
         SUNDIALS::idas SUNDIALS::cvodes SUNDIALS::kinsol SUNDIALS::nvecserial
         SUNDIALS::sunmatrixdense SUNDIALS::sunlinsoldense SUNDIALS::sunmatrixsparse
         SUNDIALS::sunlinsolklu NLopt::nlopt_cxx PkgConfig::IPOPT nlohmann_json::nlohmann_json
  PRIVATE flexinv_warnings)
