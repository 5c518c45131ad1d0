find_package(GTest REQUIRED)
include(GoogleTest)

# Plain references (one per op) and the shared test support: the OpenCL environment, the
# location of ../shared, near-equality helpers.
add_library(cn3d_test_support STATIC
  support/cl_environment.cpp
  reference/sparse_conv.cpp
  reference/voxelize.cpp)
target_link_libraries(cn3d_test_support PUBLIC cn3d_host GTest::gtest PRIVATE cn3d_warnings)
target_compile_definitions(cn3d_test_support PUBLIC
  CN3D_DEFAULT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")

# PoCL compiles kernels on first use and caches them here, so repeated test runs are fast.
set(CN3D_TEST_ENV "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache")

function(cn3d_add_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE cn3d_test_support cn3d_warnings)
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")
endfunction()

cn3d_add_test(runtime_test runtime_test.cpp)
cn3d_add_test(kernel_build_test kernel_build_test.cpp)
cn3d_add_test(point_cloud_test point_cloud_test.cpp)
cn3d_add_test(voxelize_test voxelize_test.cpp)
cn3d_add_test(kitti_label_test kitti_label_test.cpp)
cn3d_add_test(feature_map_test feature_map_test.cpp)
cn3d_add_test(rulebook_test rulebook_test.cpp)
cn3d_add_test(sparse_conv_test sparse_conv_test.cpp)
cn3d_add_test(sparse_encoder_test sparse_encoder_test.cpp)
