// The parts of centernet3d._core, one file each; module.cpp calls them in order.
//
// Arrays cross through the Python buffer protocol, not pybind11's NumPy C-API shim: inputs are
// read in place from any C-contiguous buffer (a NumPy array), outputs are buffers that NumPy
// wraps without a copy. So the module works with NumPy 1.x (Debian 12's) and 2.x alike.
#pragma once

#include <pybind11/pybind11.h>

#include <cstddef>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace cn3d::python {

namespace py = pybind11;

void bind_errors(py::module_& m);    // module.cpp: C++ exception types to Python ones
void bind_detector(py::module_& m);  // detector_binding.cpp: Detector, devices()
void bind_points(py::module_& m);    // points_binding.cpp: read/write point files, synth
void bind_tools(py::module_& m);     // tools_binding.cpp: KITTI export, eval

// Memory a NumPy array views: the buffer protocol's exporter for to_numpy.
struct OwnedBuffer {
  std::shared_ptr<void> owner;
  void* data = nullptr;
  std::string format;
  py::ssize_t itemsize = 0;
  std::vector<py::ssize_t> shape;
};
void bind_owned_buffer(py::module_& m);  // module.cpp

// A NumPy array that takes over `values` (no copy), of the given C-order shape.
py::object wrap_numpy(OwnedBuffer buffer);
template <typename T>
py::object to_numpy(std::vector<T> values, std::vector<py::ssize_t> shape) {
  auto owned = std::make_shared<std::vector<T>>(std::move(values));
  owned->reserve(1);  // a non-null pointer even for zero elements
  void* data = owned->data();
  return wrap_numpy({std::move(owned), data, py::format_descriptor<T>::format(),
                     static_cast<py::ssize_t>(sizeof(T)), std::move(shape)});
}

// A C-contiguous, aligned buffer of T values read in place; holds the export (the exporter, e.g.
// a NumPy array, cannot resize or free it) while it lives.
template <typename T>
struct InputArray {
  py::buffer_info info;
  std::span<const T> values;
  py::ssize_t rows() const { return info.shape.empty() ? 0 : info.shape[0]; }
};

// `name` in messages; `dtype` the NumPy name of T ("float32", "int32"). Not a buffer:
// TypeError. Another element type: TypeError naming the conversion. Another number of
// dimensions: ValueError. Not C-contiguous or misaligned: ValueError naming the conversion.
InputArray<float> input_array_f32(const py::handle& object, const char* name, int ndim);
InputArray<int32_t> input_array_i32(const py::handle& object, const char* name, int ndim);

}  // namespace cn3d::python
