cmake_minimum_required(VERSION 3.25)
project(centernet3d_cl VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(CN3D_BUILD_TESTS "Build the GoogleTest suite" ON)
option(CN3D_BUILD_BENCH "Build the Google Benchmark microbenchmarks" ON)
option(CN3D_WERROR "Treat compiler warnings as errors" OFF)
option(CN3D_BUILD_FUZZERS "Build only the libFuzzer targets (clang) and the format library" OFF)
option(CN3D_BUILD_PACKAGE "Build the shared library libcenternet3d and its install rules (api/)" ON)
option(CN3D_BUILD_PYTHON "Build the Python module centernet3d._core (pip install . turns it on)" OFF)

find_package(OpenCL REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(PNG REQUIRED)

# Warnings for the project's own targets (not for third-party headers).
add_library(cn3d_warnings INTERFACE)
target_compile_options(cn3d_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                               -Wno-sign-conversion)
if(CN3D_WERROR)
  target_compile_options(cn3d_warnings INTERFACE -Werror)
endif()

# The fuzz build (preset `fuzz`): the file-format library and tests/fuzz, nothing that needs
# an OpenCL device.
if(CN3D_BUILD_FUZZERS)
  add_subdirectory(host)
  add_subdirectory(tests/fuzz)
  return()
endif()

# The shared library (api/) and the Python module link the static libraries below into shared
# objects, so those are position-independent (on x86-64 and aarch64 that costs no measurable time).
if(CN3D_BUILD_PACKAGE OR CN3D_BUILD_PYTHON)
  set(CMAKE_POSITION_INDEPENDENT_CODE ON)
endif()

# One OpenCL API level for the whole tree: 1.2, so any vendor's driver works.
add_library(cn3d_opencl INTERFACE)
target_compile_definitions(cn3d_opencl INTERFACE CL_TARGET_OPENCL_VERSION=120
                                                 CL_HPP_TARGET_OPENCL_VERSION=120
                                                 CL_HPP_MINIMUM_OPENCL_VERSION=120)
target_link_libraries(cn3d_opencl INTERFACE OpenCL::OpenCL)

add_subdirectory(kernels)
add_subdirectory(runtime)
add_subdirectory(host)
if(CN3D_BUILD_PACKAGE)
  add_subdirectory(api)
endif()
if(CN3D_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(CN3D_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CN3D_BUILD_BENCH)
  add_subdirectory(bench)
endif()
