# Model versus measurement: reading recordings, the comparison that does not drift, validation,
# and the diagnosis that fits candidate effects and parameters (NLopt, only here).
add_library(flexinv_identification STATIC
  measurement.cpp data_comparison.cpp validate.cpp noise_floor.cpp candidates.cpp diagnose.cpp)
target_link_libraries(flexinv_identification PUBLIC flexinv_problems flexinv_numerics
                      PRIVATE NLopt::nlopt_cxx flexinv_warnings)
