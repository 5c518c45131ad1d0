# The Python module centernet3d._core (pybind11, Debian's pybind11-dev), built by
# `pip install .` through scikit-build-core (pyproject.toml). It links the static libraries,
# kernels embedded, so the wheel needs nothing beside it but an OpenCL ICD loader.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.10 CONFIG REQUIRED)

pybind11_add_module(_core MODULE NO_EXTRAS
  src/module.cpp
  src/detector_binding.cpp
  src/points_binding.cpp
  src/tools_binding.cpp)
target_link_libraries(_core PRIVATE cn3d_host cn3d_warnings)

# Only this component goes into the wheel (pyproject.toml install.components).
install(TARGETS _core LIBRARY DESTINATION centernet3d COMPONENT python EXCLUDE_FROM_ALL)
