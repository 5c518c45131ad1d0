# The OpenCL plumbing. Knows nothing of CenterNet3D.
add_library(cn3d_runtime STATIC arena.cpp context.cpp device.cpp error.cpp kernel_source.cpp
                                lifetime_plan.cpp limits.cpp profiler.cpp program_cache.cpp)
target_include_directories(cn3d_runtime PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(cn3d_runtime PUBLIC cn3d_opencl cn3d_kernels PRIVATE cn3d_warnings)
