// The on-disk program binary cache (runtime/program_cache.h) on the test device: a second
// context loads what the first built, and every damaged entry (corrupt, truncated, stale, a
// binary the driver refuses) is rebuilt and rewritten, never handed on or crashed on.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "runtime/buffer.h"
#include "runtime/context.h"
#include "runtime/program_cache.h"
#include "tests/support/cl_environment.h"

namespace cn3d::rt {
namespace {

namespace fs = std::filesystem;

const std::string kSource =
    "__kernel void add(__global float* x, const float v) { x[get_global_id(0)] += v; }\n";
const std::string kOtherSource =
    "__kernel void mul(__global float* x, const float v) { x[get_global_id(0)] *= v; }\n";

class ProgramCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("cn3d-program-cache-test-" + std::to_string(::getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // A fresh context on the test device with the cache in dir_; builds kSource, runs it once
  // (checks the program works) and returns the cache's counts.
  ProgramCache::Stats build_and_run(const std::string& source = kSource) {
    Context context(test::context().device());
    context.use_program_cache(dir_);
    const cl::Program& program = context.program_from_text(source);
    cl_int status = CL_SUCCESS;
    const bool add = source == kSource;
    cl::Kernel kernel(program, add ? "add" : "mul", &status);
    EXPECT_EQ(status, CL_SUCCESS);
    Buffer<float> x(context, 4);
    x.fill(context.queue(), 2.0f);
    kernel.setArg(0, x.cl());
    kernel.setArg(1, 3.0f);
    context.enqueue(kernel, "cache_test", cl::NDRange(4));
    const auto values = x.read(context.queue());
    EXPECT_EQ(values, std::vector<float>(4, add ? 5.0f : 6.0f));
    return context.program_stats();
  }

  fs::path entry() const {
    ProgramCache cache(dir_);
    return cache.entry_path(test::context().device(), kSource, BuildOptions().str());
  }

  std::string read_entry() const {
    std::ifstream in(entry(), std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }
  void write_entry(const std::string& data) const {
    std::ofstream(entry(), std::ios::binary | std::ios::trunc) << data;
  }

  // Writes `damaged`, then checks the next context rejects it, rebuilds and rewrites the entry
  // (which the context after loads).
  void expect_rebuilt(const std::string& damaged, const char* what) {
    write_entry(damaged);
    const auto stats = build_and_run();
    EXPECT_EQ(stats.rejected, 1u) << what;
    EXPECT_EQ(stats.built, 1u) << what;
    EXPECT_EQ(stats.loaded, 0u) << what;
    const auto again = build_and_run();
    EXPECT_EQ(again.loaded, 1u) << what << ": the entry was not rewritten";
    EXPECT_EQ(again.built, 0u) << what;
  }

  fs::path dir_;
};

TEST_F(ProgramCacheTest, SecondContextLoadsWhatTheFirstBuilt) {
  const auto first = build_and_run();
  EXPECT_EQ(first.built, 1u);
  EXPECT_EQ(first.loaded, 0u);
  if (first.store_failures > 0) GTEST_SKIP() << "the driver offers no program binaries";
  ASSERT_TRUE(fs::exists(entry()));
  const auto second = build_and_run();
  EXPECT_EQ(second.built, 0u);
  EXPECT_EQ(second.loaded, 1u);
  EXPECT_EQ(second.rejected, 0u);
  // Other source, other entry.
  const auto other = build_and_run(kOtherSource);
  EXPECT_EQ(other.built, 1u);
  EXPECT_EQ(other.loaded, 0u);
}

TEST_F(ProgramCacheTest, DamagedEntriesAreRebuiltNeverUsed) {
  if (build_and_run().store_failures > 0) GTEST_SKIP() << "the driver offers no program binaries";
  const std::string good = read_entry();
  ASSERT_GT(good.size(), 200u);

  std::string corrupt = good;
  for (size_t i = corrupt.size() / 2; i < corrupt.size() / 2 + 64; ++i) corrupt[i] ^= 0x5a;
  expect_rebuilt(corrupt, "corrupt binary");
  expect_rebuilt(good.substr(0, good.size() - 100), "truncated");
  expect_rebuilt(good.substr(0, 10), "header cut short");
  expect_rebuilt("", "empty file");
  std::string bad_magic = good;
  bad_magic[0] = 'X';
  expect_rebuilt(bad_magic, "wrong magic");

  // Stale: another program's (valid) entry under this key's name.
  build_and_run(kOtherSource);
  ProgramCache cache(dir_);
  std::ifstream other(
      cache.entry_path(test::context().device(), kOtherSource, BuildOptions().str()),
      std::ios::binary);
  expect_rebuilt({std::istreambuf_iterator<char>(other), std::istreambuf_iterator<char>()},
                 "stale (another key's entry)");
}

TEST_F(ProgramCacheTest, GarbageBinaryWithAValidHeaderIsRefusedByTheDriverAndRebuilt) {
  if (build_and_run().store_failures > 0) GTEST_SKIP() << "the driver offers no program binaries";
  // Rewrite the binary as garbage and fix up its length and hash, so only the driver can tell.
  const std::string good = read_entry();
  const std::string key_end = " bytes\n";
  const size_t header = good.find(key_end) + key_end.size();
  ASSERT_NE(header, std::string::npos);
  const std::string garbage(4096, '\x7f');
  uint64_t hash = 0xcbf29ce484222325ull;
  for (const char c : garbage) {
    hash ^= static_cast<unsigned char>(c);
    hash *= 0x100000001b3ull;
  }
  std::string entry_data = good.substr(0, header);
  for (const uint64_t value : {static_cast<uint64_t>(garbage.size()), hash})
    for (int i = 0; i < 8; ++i) entry_data.push_back(static_cast<char>((value >> (8 * i)) & 0xff));
  expect_rebuilt(entry_data + garbage, "garbage binary, valid header");
}

TEST_F(ProgramCacheTest, UnwritableDirectoryOnlyCostsSpeed) {
  fs::create_directories(dir_);
  std::ofstream(dir_ / "file") << "x";
  Context context(test::context().device());
  context.use_program_cache(dir_ / "file" / "below");  // a directory under a file: unwritable
  context.program_from_text(kSource);
  EXPECT_EQ(context.program_stats().built, 1u);
  EXPECT_EQ(context.program_stats().store_failures, 1u);
}

TEST(ProgramCacheDefaultDir, EnvironmentVariable) {
  const char* saved = std::getenv("CN3D_PROGRAM_CACHE_DIR");
  const std::string old = saved ? saved : "";
  ::setenv("CN3D_PROGRAM_CACHE_DIR", "off", 1);
  EXPECT_TRUE(ProgramCache::default_dir().empty());
  ::setenv("CN3D_PROGRAM_CACHE_DIR", "/some/where", 1);
  EXPECT_EQ(ProgramCache::default_dir(), fs::path("/some/where"));
  ::unsetenv("CN3D_PROGRAM_CACHE_DIR");
  EXPECT_FALSE(ProgramCache::default_dir().empty() && std::getenv("HOME") != nullptr);
  if (saved) ::setenv("CN3D_PROGRAM_CACHE_DIR", old.c_str(), 1);
}

}  // namespace
}  // namespace cn3d::rt
