# Every .cl file here is embedded into the binary: one generated header per file in the build
# tree, and a generated registry that maps each file name to its text. Editing a .cl file
# regenerates its header and rebuilds what includes it; adding one needs a CMake re-run, which
# CONFIGURE_DEPENDS triggers by itself.
file(GLOB CN3D_KERNEL_FILES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cl")
list(SORT CN3D_KERNEL_FILES)
set(CN3D_KERNEL_FILES "${CN3D_KERNEL_FILES}" PARENT_SCOPE)

set(gen_dir "${CMAKE_CURRENT_BINARY_DIR}/generated")
set(headers "")
set(includes "")
set(entries "")
foreach(cl_file IN LISTS CN3D_KERNEL_FILES)
  get_filename_component(name "${cl_file}" NAME)
  string(MAKE_C_IDENTIFIER "kernel_${name}" symbol)
  set(header "${gen_dir}/${name}.h")
  add_custom_command(
    OUTPUT "${header}"
    COMMAND "${CMAKE_COMMAND}" -DINPUT=${cl_file} -DOUTPUT=${header} -DSYMBOL=${symbol}
            -P "${PROJECT_SOURCE_DIR}/cmake/EmbedFile.cmake"
    DEPENDS "${cl_file}" "${PROJECT_SOURCE_DIR}/cmake/EmbedFile.cmake"
    COMMENT "Embedding kernels/${name}"
    VERBATIM)
  list(APPEND headers "${header}")
  string(APPEND includes "#include \"${name}.h\"\n")
  string(APPEND entries "    {\"${name}\", {${symbol}, sizeof(${symbol}) - 1}},\n")
endforeach()

configure_file(embedded_sources.cpp.in "${gen_dir}/embedded_sources.cpp" @ONLY)
add_library(cn3d_kernels STATIC "${gen_dir}/embedded_sources.cpp" ${headers})
target_include_directories(cn3d_kernels PRIVATE "${gen_dir}" PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(cn3d_kernels PRIVATE cn3d_warnings)
