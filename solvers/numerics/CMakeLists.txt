# General numerical methods: collocation BVP solver, small and banded LU, Hermite interpolation,
# Savitzky-Golay filters and spectra, the SUNDIALS workspace. Includes nothing from problems/.
add_library(flexinv_numerics STATIC bvp_collocation.cpp savitzky_golay.cpp spectra.cpp sundials.cpp)
target_include_directories(flexinv_numerics PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(flexinv_numerics
  PUBLIC Eigen3::Eigen SUNDIALS::idas SUNDIALS::nvecserial SUNDIALS::sunmatrixdense
  PRIVATE flexinv_warnings)
