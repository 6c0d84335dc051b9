# Every dependency comes from Debian packages (scripts/install-deps.sh installs them).
find_package(PkgConfig REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
# URDF (spatial arms): the field's parser, urdfdom.
find_package(urdfdom REQUIRED CONFIG)
# NLopt ships a C and a C++ config; the C++ one provides NLopt::nlopt_cxx (nlopt.hpp).
find_package(NLopt REQUIRED CONFIG PATHS /usr/lib/x86_64-linux-gnu/cmake/nlopt_cxx NO_DEFAULT_PATH)
# IDAS, never IDA: both export the same symbols and the linker would pick silently.
find_package(SUNDIALS 6.4 REQUIRED CONFIG COMPONENTS
  idas nvecserial sunmatrixdense sunlinsoldense)
# Ipopt 3.11 has no CMake config; the pkg-config target carries -DHAVE_CSTDDEF.
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
find_package(fastcdr REQUIRED CONFIG)
find_package(fastrtps 2.9 REQUIRED CONFIG)
if(FLEXINV_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
if(FLEXINV_BUILD_BENCH)
  find_package(benchmark QUIET)
endif()
