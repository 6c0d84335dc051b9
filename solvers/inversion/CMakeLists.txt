# Inversion: the method registry, the shared grid driver, the methods (one method_<name>.cpp
# each) and the comparison of methods. The `optimal` method links Ipopt (PkgConfig::IPOPT) here,
# and only here: nlp_ipopt.cpp is the one file that includes it; its spline variant links NLopt
# (optimal_spline.cpp).
add_library(flexinv_inversion STATIC
  result.cpp summary_json.cpp method.cpp registry.cpp grid.cpp invert.cpp servo_constraints.cpp
  servo_inverse.cpp method_rigid.cpp method_dae.cpp method_bvp.cpp method_optimal.cpp
  transcription.cpp nlp_ipopt.cpp optimal_spline.cpp compare.cpp)
target_link_libraries(flexinv_inversion PUBLIC flexinv_simulation nlohmann_json::nlohmann_json
                      PRIVATE flexinv_warnings PkgConfig::IPOPT NLopt::nlopt_cxx)
