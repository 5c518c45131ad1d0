find_package(benchmark REQUIRED)
find_package(OpenMP REQUIRED)

# The same-run SGEMM ceiling (Eigen, OpenMP threads) that kernel benchmarks report ratios to.
add_library(cn3d_bench_support STATIC support/sgemm_ceiling.cpp support/fma_peak.cpp)
target_include_directories(cn3d_bench_support PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(cn3d_bench_support PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX
                                         PRIVATE cn3d_warnings)
# The ceiling must be the machine's real SGEMM speed: without -march Eigen runs SSE2 without FMA
# and every ratio against it would flatter the kernels (measured 1.6-1.7x slower here).
# On AVX-512 machines GCC 12 reports a false maybe-uninitialized inside its own avx512fintrin.h
# (the `__m512 __Y = __Y;` idiom, GCC bug 105593) once Eigen's AVX-512 path is inlined here.
set_source_files_properties(support/sgemm_ceiling.cpp PROPERTIES COMPILE_OPTIONS
                            "-O3;-march=native;-Wno-maybe-uninitialized")
# The FMA peak loop likewise: the widest vectors this machine has.
set_source_files_properties(support/fma_peak.cpp PROPERTIES COMPILE_OPTIONS "-O3;-march=native")
target_compile_definitions(cn3d_bench_support PUBLIC
  CN3D_DEFAULT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")

function(cn3d_add_bench name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE cn3d_host cn3d_bench_support benchmark::benchmark
                                        cn3d_warnings)
endfunction()

cn3d_add_bench(voxelize_bench voxelize_bench.cpp)
cn3d_add_bench(kswarp_peaks_bench kswarp_peaks_bench.cpp)
cn3d_add_bench(sparse_encoder_bench sparse_encoder_bench.cpp)
cn3d_add_bench(deform_conv2d_bench deform_conv2d_bench.cpp)
cn3d_add_bench(conv2d_bench conv2d_bench.cpp)

add_executable(sgemm_ceiling sgemm_ceiling_main.cpp)
target_link_libraries(sgemm_ceiling PRIVATE cn3d_bench_support cn3d_warnings)
