// Every kernels/*.cl file builds on the test device with its default tunables: the syntax check
// CI runs on PoCL.
#include <gtest/gtest.h>

#include "runtime/embedded_sources.h"
#include "runtime/error.h"
#include "tests/support/cl_environment.h"

namespace cn3d {
namespace {

TEST(KernelBuild, EveryEmbeddedSourceBuilds) {
  const auto& sources = rt::embedded_kernel_sources();
  ASSERT_FALSE(sources.empty());
  for (const auto& [name, text] : sources) {
    SCOPED_TRACE(std::string(name));
    try {
      test::context().program(name);
    } catch (const rt::ClError& error) {
      ADD_FAILURE() << error.what();
    }
  }
}

}  // namespace
}  // namespace cn3d
