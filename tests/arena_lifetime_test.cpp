// Buffers planned by lifetime (runtime/lifetime_plan.h, runtime/arena.h): who shares memory
// with whom, and that the shared plan is never larger than the unshared one.
#include <gtest/gtest.h>

#include <climits>
#include <vector>

#include "runtime/arena.h"
#include "runtime/lifetime_plan.h"
#include "tests/support/cl_environment.h"

namespace cn3d::rt {
namespace {

TEST(PlanSharing, DisjointLifetimesShareOverlappingOnesDoNot) {
  // a [0,1] and b [1,2] overlap; c [2,3] misses a; d [0,3] overlaps everything.
  const std::vector<size_t> bytes{100, 80, 60, 10};
  const std::vector<Lifetime> lives{{0, 1}, {1, 2}, {2, 3}, {0, 3}};
  const SharingPlan plan = plan_sharing(bytes, lives);
  EXPECT_EQ(plan.slot_of[0], plan.slot_of[2]);
  EXPECT_NE(plan.slot_of[0], plan.slot_of[1]);
  EXPECT_NE(plan.slot_of[3], plan.slot_of[0]);
  EXPECT_NE(plan.slot_of[3], plan.slot_of[1]);
  EXPECT_EQ(plan.total_bytes(), 100u + 80u + 10u);
  EXPECT_EQ(peak_live_bytes(bytes, lives), 100u + 80u + 10u);  // at step 1
}

TEST(PlanSharing, EverySlotHoldsItsBuffersAndNoTwoOverlap) {
  // A pseudo-random plan: the invariants hold for any input.
  std::vector<size_t> bytes;
  std::vector<Lifetime> lives;
  unsigned state = 12345;
  const auto next = [&] { return state = state * 1103515245u + 12345u, (state >> 16) & 0x7fff; };
  for (int i = 0; i < 60; ++i) {
    const int first = static_cast<int>(next() % 8);
    bytes.push_back(1 + next() % 1000);
    lives.push_back({first, first + static_cast<int>(next() % 3)});
  }
  const SharingPlan plan = plan_sharing(bytes, lives);
  size_t unshared = 0;
  for (size_t i = 0; i < bytes.size(); ++i) {
    unshared += bytes[i];
    EXPECT_LE(bytes[i], plan.slot_bytes[plan.slot_of[i]]);
    for (size_t j = i + 1; j < bytes.size(); ++j) {
      if (plan.slot_of[i] == plan.slot_of[j]) {
        EXPECT_FALSE(lives[i].overlaps(lives[j]));
      }
    }
  }
  EXPECT_LE(plan.total_bytes(), unshared);
  EXPECT_GE(plan.total_bytes(), peak_live_bytes(bytes, lives));
}

TEST(PlanSharing, RejectsMismatchedInput) {
  EXPECT_THROW(plan_sharing({1, 2}, {{0, 0}}), std::invalid_argument);
  EXPECT_THROW(plan_sharing({1}, {{2, 1}}), std::invalid_argument);
}

TEST(BufferArena, StepsShareMemoryOutputsLiveIntoTheNextStep) {
  auto& context = test::context();
  BufferArena arena;
  const auto persistent = arena.plan<float>("persistent", 10);  // before any step: whole frame
  arena.begin_step(0);
  const auto scratch0 = arena.plan<float>("scratch0", 100);
  const auto result0 = arena.plan_output<float>("result0", 50);
  arena.begin_step(1);
  const auto scratch1 = arena.plan<float>("scratch1", 100);
  arena.begin_step(2);
  const auto scratch2 = arena.plan<float>("scratch2", 40);
  EXPECT_EQ(arena.planned_bytes(), (10u + 100 + 50 + 100 + 40) * 4);
  const size_t before = context.allocation_count();
  arena.allocate(context);
  // scratch0 and scratch1 share one allocation; scratch2 (step 2) takes the smallest free one,
  // result0's (steps 0-1); persistent has its own.
  EXPECT_EQ(context.allocation_count(), before + 3);
  EXPECT_EQ(arena.allocated_bytes(), (100u + 50 + 10) * 4);
  EXPECT_EQ(arena.get(scratch0).cl()(), arena.get(scratch1).cl()());
  EXPECT_EQ(arena.get(result0).cl()(), arena.get(scratch2).cl()());
  EXPECT_NE(arena.get(result0).cl()(), arena.get(scratch1).cl()());
  EXPECT_NE(arena.get(persistent).cl()(), arena.get(scratch0).cl()());
  EXPECT_EQ(arena.get(scratch2).size(), 40u);  // the view keeps its own size
  EXPECT_NE(arena.report().find("400 bytes: scratch0, scratch1\n"), std::string::npos);
  EXPECT_NE(arena.report().find("200 bytes: result0, scratch2\n"), std::string::npos);
}

TEST(BufferArena, KeptOutputsAndNoSharing) {
  auto& context = test::context();
  BufferArena kept;
  kept.begin_step(0);
  const auto result = kept.plan_output<float>("result", 10);
  kept.keep_outputs_until(5);
  kept.begin_step(3);
  const auto late = kept.plan<float>("late", 10);
  kept.allocate(context);
  EXPECT_NE(kept.get(result).cl()(), kept.get(late).cl()());  // result lives to step 5

  BufferArena unshared;
  unshared.set_sharing(false);
  unshared.begin_step(0);
  const auto a = unshared.plan<float>("a", 10);
  unshared.begin_step(1);
  const auto b = unshared.plan<float>("b", 10);
  unshared.allocate(context);
  EXPECT_NE(unshared.get(a).cl()(), unshared.get(b).cl()());
  EXPECT_EQ(unshared.allocated_bytes(), unshared.planned_bytes());
  EXPECT_THROW(unshared.set_sharing(true), std::logic_error);
}

}  // namespace
}  // namespace cn3d::rt
