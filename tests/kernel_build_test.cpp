// Every kernels/*.cl file builds on the test device with its default tunables: the syntax check
// CI runs on PoCL (scripts/check-kernels-strict.sh is the strict one); and no kernel depends on
// its work-group shape.
#include <gtest/gtest.h>

#include <regex>
#include <string>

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

// rt::Context::enqueue shrinks an op's preferred local size where a device allows fewer
// work-items (runtime/limits.h). That is only safe while no kernel depends on its work-group
// shape: a kernel that starts to use local memory, barriers or group ids must fix its own local
// size against the device limits instead, and this test says so.
TEST(KernelBuild, NoKernelDependsOnItsWorkGroupShape) {
  const std::regex comments(R"(//[^\n]*|/\*[\s\S]*?\*/)");
  const std::regex shape_dependent(
      R"(\b(barrier|mem_fence|read_mem_fence|write_mem_fence|get_local_id|get_local_size|)"
      R"(get_group_id|get_num_groups|get_enqueued_local_size|work_group_\w+|__local)\b|)"
      R"(\blocal\s+(const\s+)?(u?(char|short|int|long)|float|half|double)\d*\b)");
  for (const auto& [name, text] : rt::embedded_kernel_sources()) {
    const std::string code = std::regex_replace(std::string(text), comments, " ");
    std::smatch match;
    EXPECT_FALSE(std::regex_search(code, match, shape_dependent))
        << name << " uses '" << match.str() << "'";
  }
}

}  // namespace
}  // namespace cn3d
