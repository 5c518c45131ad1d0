# libcenternet3d, the installed C++ package: one shared library holding the runtime (static
# libraries, kernels embedded), its one public header, and a CMake package config so that
#   find_package(centernet3d REQUIRED)
#   target_link_libraries(app PRIVATE centernet3d::centernet3d)
# works against `cmake --install` (docs/install.md). OpenCL, Eigen, nlohmann_json and libpng
# stay private: the header is standard C++, and only libcenternet3d's own dynamic dependencies
# (the OpenCL ICD loader, libpng) must be present where it runs.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# The target is cn3d_api (the CLI executable is `centernet3d`); the file and the exported name
# are centernet3d.
add_library(cn3d_api SHARED centernet3d.cpp)
add_library(centernet3d::centernet3d ALIAS cn3d_api)
target_include_directories(cn3d_api PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
  "$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>")
target_link_libraries(cn3d_api PRIVATE cn3d_host cn3d_warnings)
target_compile_features(cn3d_api PUBLIC cxx_std_20)
# Export the public API only (CENTERNET3D_EXPORT): the static libraries' symbols and the inline
# code the facade instantiates stay inside (no clash with a consumer's own Eigen, nlohmann_json
# or OpenCL C++ wrapper).
set_target_properties(cn3d_api PROPERTIES
  OUTPUT_NAME centernet3d
  EXPORT_NAME centernet3d
  CXX_VISIBILITY_PRESET hidden
  VISIBILITY_INLINES_HIDDEN ON
  VERSION ${PROJECT_VERSION}
  SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
target_link_options(cn3d_api PRIVATE "LINKER:--exclude-libs,ALL")

install(TARGETS cn3d_api EXPORT centernet3d-targets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/centernet3d DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
set(config_dir "${CMAKE_INSTALL_LIBDIR}/cmake/centernet3d")
install(EXPORT centernet3d-targets NAMESPACE centernet3d:: DESTINATION "${config_dir}")
configure_package_config_file(centernet3d-config.cmake.in
  "${CMAKE_CURRENT_BINARY_DIR}/centernet3d-config.cmake" INSTALL_DESTINATION "${config_dir}")
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/centernet3d-config-version.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/centernet3d-config.cmake"
              "${CMAKE_CURRENT_BINARY_DIR}/centernet3d-config-version.cmake"
        DESTINATION "${config_dir}")
