// centernet3d._core: the C++ runtime for Python. The Python package (centernet3d/__init__.py)
// wraps it; _core.pyi describes it for type checkers.
#include <pybind11/pybind11.h>

#include <bit>
#include <cstdint>
#include <string>

#include "python/src/bindings.h"
#include "runtime/error.h"

namespace cn3d::python {

void bind_errors(py::module_& m) {
  // OpenCL failures (out of resources, a lost device, a failed build) carry the CL error name
  // and the call in their message; everything else keeps pybind11's standard mapping
  // (std::invalid_argument -> ValueError, std::runtime_error -> RuntimeError, ...).
  py::register_exception<rt::ClError>(m, "DeviceError", PyExc_RuntimeError);
}

void bind_owned_buffer(py::module_& m) {
  py::class_<OwnedBuffer>(m, "_OwnedBuffer", py::buffer_protocol())
      .def_buffer([](const OwnedBuffer& b) {
        std::vector<py::ssize_t> strides(b.shape.size());
        py::ssize_t stride = b.itemsize;
        for (size_t i = b.shape.size(); i-- > 0;) {
          strides[i] = stride;
          stride *= b.shape[i];
        }
        return py::buffer_info(b.data, b.itemsize, b.format,
                               static_cast<py::ssize_t>(b.shape.size()), b.shape, strides,
                               /*readonly=*/false);
      });
}

py::object wrap_numpy(OwnedBuffer buffer) {
  return py::module_::import("numpy").attr("asarray")(py::cast(std::move(buffer)));
}

namespace {

template <typename T>
InputArray<T> input_array(const py::handle& object, const char* name, int ndim, const char* dtype) {
  const std::string convert =
      std::string("; convert once with np.ascontiguousarray(") + name + ", dtype=np." + dtype + ")";
  if (!PyObject_CheckBuffer(object.ptr()))
    throw py::type_error(std::string(name) + " must be a NumPy array, got " +
                         std::string(py::str(py::type::of(object).attr("__name__"))));
  InputArray<T> in{py::reinterpret_borrow<py::buffer>(object).request(), {}};
  const py::buffer_info& info = in.info;
  // NumPy's native float32 exports "f"; "<f" / "=f" name the same on a little-endian machine.
  const std::string native = py::format_descriptor<T>::format();
  const bool same = info.itemsize == static_cast<py::ssize_t>(sizeof(T)) &&
                    (info.format == native || info.format == "=" + native ||
                     (info.format == "<" + native && std::endian::native == std::endian::little));
  if (!same) {
    const std::string got = py::hasattr(object, "dtype")
                                ? std::string(py::str(object.attr("dtype")))
                                : "buffer format '" + info.format + "'";
    throw py::type_error(std::string(name) + " must be " + dtype + ", got " + got + convert);
  }
  if (info.ndim != ndim)
    throw py::value_error(std::string(name) + " must have " + std::to_string(ndim) +
                          " dimensions, got " + std::to_string(info.ndim));
  py::ssize_t expected = info.itemsize;
  for (py::ssize_t i = info.ndim; i-- > 0;) {
    if (info.shape[static_cast<size_t>(i)] > 1 && info.strides[static_cast<size_t>(i)] != expected)
      throw py::value_error(std::string(name) + " is not C-contiguous" + convert);
    expected *= info.shape[static_cast<size_t>(i)];
  }
  if (reinterpret_cast<std::uintptr_t>(info.ptr) % alignof(T) != 0)
    throw py::value_error(std::string(name) + " is not aligned to " + std::to_string(alignof(T)) +
                          " bytes" + convert);
  in.values = {static_cast<const T*>(info.ptr), static_cast<size_t>(info.size)};
  return in;
}

}  // namespace

InputArray<float> input_array_f32(const py::handle& object, const char* name, int ndim) {
  return input_array<float>(object, name, ndim, "float32");
}
InputArray<int32_t> input_array_i32(const py::handle& object, const char* name, int ndim) {
  return input_array<int32_t>(object, name, ndim, "int32");
}

}  // namespace cn3d::python

PYBIND11_MODULE(_core, m) {
  m.doc() = "centernet3d-cl's OpenCL CenterNet3D runtime (see the centernet3d package)";
  cn3d::python::bind_errors(m);
  cn3d::python::bind_owned_buffer(m);
  cn3d::python::bind_detector(m);
  cn3d::python::bind_points(m);
  cn3d::python::bind_tools(m);
}
