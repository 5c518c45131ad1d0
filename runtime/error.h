// One exception type for every OpenCL failure: the CL error name, the call site and, for
// program builds, the full build log.
#pragma once

#include <stdexcept>
#include <string>

#include "runtime/cl.h"

namespace cn3d::rt {

// "CL_OUT_OF_RESOURCES" for -5, "CL_UNKNOWN_ERROR(-9999)" for codes it does not know.
std::string cl_error_name(cl_int code);

class ClError : public std::runtime_error {
 public:
  ClError(cl_int code, std::string where, std::string build_log = {});

  cl_int code() const noexcept { return code_; }
  const std::string& where() const noexcept { return where_; }
  const std::string& build_log() const noexcept { return build_log_; }

 private:
  cl_int code_;
  std::string where_;
  std::string build_log_;
};

// Throws ClError unless code is CL_SUCCESS. `where` names the call, e.g. "clEnqueueReadBuffer".
inline void check(cl_int code, const char* where) {
  if (code != CL_SUCCESS) throw ClError(code, where);
}

}  // namespace cn3d::rt
