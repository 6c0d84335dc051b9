# Transport: DDS types (generated), participant profiles, server, client, trajectory store.

# C++ for the IDL types, generated at build time, always with -typeobject (DESIGN.md: code with
# and without type objects must never meet on a domain).
set(FLEXINV_IDL ${PROJECT_SOURCE_DIR}/idl/flexinv.idl)
set(GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(GEN_SRCS ${GEN_DIR}/flexinv.cxx ${GEN_DIR}/flexinvPubSubTypes.cxx ${GEN_DIR}/flexinvTypeObject.cxx)
find_program(FASTDDSGEN fastddsgen REQUIRED)
add_custom_command(
  OUTPUT ${GEN_SRCS} ${GEN_DIR}/flexinv.h ${GEN_DIR}/flexinvPubSubTypes.h ${GEN_DIR}/flexinvTypeObject.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}
  COMMAND ${FASTDDSGEN} -typeobject -replace -d ${GEN_DIR} ${FLEXINV_IDL}
  DEPENDS ${FLEXINV_IDL}
  COMMENT "fastddsgen -typeobject idl/flexinv.idl"
  VERBATIM)
add_library(flexinv_msgs STATIC ${GEN_SRCS} type_registration.cpp)
target_include_directories(flexinv_msgs SYSTEM PUBLIC ${GEN_DIR})
target_link_libraries(flexinv_msgs PUBLIC fastrtps fastcdr)
# Every generated constructor registers all the types again: after the first, those calls go to a
# wrapper that returns at once (type_registration.cpp). registerflexinvTypes(), mangled.
target_link_options(flexinv_msgs INTERFACE "LINKER:--wrap=_Z20registerflexinvTypesv")
set_target_properties(flexinv_msgs PROPERTIES POSITION_INDEPENDENT_CODE ON)
# The generated sources instantiate fastcdr 1.0's Cdr.h templates, whose uint8_t == Endianness
# comparisons clang rejects in C++20 as ambiguous (rewritten reversed operators); they need
# nothing of C++20. (GCC accepts them; the fuzz build, with clang, needs this.)
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  set_target_properties(flexinv_msgs PROPERTIES CXX_STANDARD 17)
endif()

pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET sqlite3)
find_package(OpenSSL REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)

add_library(flexinv_service STATIC
  dds_profile.cpp bus.cpp codec.cpp store.cpp export.cpp worker.cpp server.cpp client.cpp
  trace.cpp)
target_include_directories(flexinv_service PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(flexinv_service SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(flexinv_service
  PUBLIC flexinv_inversion flexinv_msgs fastrtps fastcdr nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::SQLITE3 OpenSSL::Crypto ${HDF5_C_LIBRARIES} PkgConfig::MATIO flexinv_warnings)
