cmake_minimum_required(VERSION 3.25)
project(flexinv VERSION 0.1.0 DESCRIPTION "Feedforward inversion for flexible manipulators"
        LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(FLEXINV_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(FLEXINV_BUILD_TESTS "Build the test suite" ON)
option(FLEXINV_BUILD_BENCH "Build the benchmarks (Google Benchmark)" ON)
option(FLEXINV_FUZZ "Build the libFuzzer targets of tests/fuzz/ only (clang; scripts/fuzz.sh)" OFF)

include(cmake/Dependencies.cmake)

# Warnings for our own code only; generated and third-party code is kept out.
add_library(flexinv_warnings INTERFACE)
target_compile_options(flexinv_warnings INTERFACE -Wall -Wextra -Wpedantic)
if(FLEXINV_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

if(FLEXINV_FUZZ)
  # Every library instrumented for coverage and checked by the sanitizers; only the targets link
  # libFuzzer's main.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
  set(FLEXINV_BUILD_TESTS OFF)
  set(FLEXINV_BUILD_BENCH OFF)
endif()

add_subdirectory(problems)
add_subdirectory(solvers)
add_subdirectory(service)
if(FLEXINV_FUZZ)
  add_subdirectory(tests/fuzz)
  return()
endif()
add_subdirectory(clients)

if(FLEXINV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FLEXINV_BUILD_BENCH AND benchmark_FOUND)
  add_subdirectory(bench)
endif()
