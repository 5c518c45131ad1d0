# libFuzzer targets for the file formats (preset `fuzz`, clang): one executable per parser,
# run by scripts/fuzz.sh over a copy of its seed corpus in corpus/<target>/.
set(CN3D_FUZZ_TARGETS point_cloud calib label model_config model_file)
foreach(target IN LISTS CN3D_FUZZ_TARGETS)
  add_executable(${target}_fuzz ${target}_fuzz.cpp)
  target_link_libraries(${target}_fuzz PRIVATE cn3d_formats cn3d_warnings)
  target_link_options(${target}_fuzz PRIVATE -fsanitize=fuzzer)
endforeach()

# The seed generator (a plain program: its own main, no libFuzzer).
add_executable(fuzz_make_seeds make_seeds.cpp)
target_link_libraries(fuzz_make_seeds PRIVATE cn3d_formats cn3d_warnings)
target_compile_definitions(fuzz_make_seeds PRIVATE CN3D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
