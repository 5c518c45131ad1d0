// Buffers planned by lifetime (runtime/lifetime_plan.h, runtime/arena.h): who shares memory
// with whom, and that the shared plan is never larger than the unshared one.
#include <gtest/gtest.h>

#include <climits>
#include <string>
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

TEST(PlanOffsets, BuffersLiveAtOnceNeverOverlap) {
  // a [0,1] 100, b [1,2] 80, c [2,3] 60, d [0,3] 10 at alignment 16: a@0, b@112 (after a),
  // c@0 (a is gone by step 2), d after b.
  const std::vector<size_t> bytes{100, 80, 60, 10};
  const std::vector<Lifetime> lives{{0, 1}, {1, 2}, {2, 3}, {0, 3}};
  const OffsetPlan plan = plan_offsets(bytes, lives, 16);
  EXPECT_EQ(plan.offset_of, (std::vector<size_t>{0, 112, 0, 192}));
  EXPECT_EQ(plan.pool_bytes, 202u);
  EXPECT_THROW(plan_offsets(bytes, lives, 0), std::invalid_argument);

  // The invariants on a pseudo-random plan.
  std::vector<size_t> many;
  std::vector<Lifetime> many_lives;
  unsigned state = 777;
  const auto next = [&] { return state = state * 1103515245u + 12345u, (state >> 16) & 0x7fff; };
  for (int i = 0; i < 80; ++i) {
    const int first = static_cast<int>(next() % 8);
    many.push_back(1 + next() % 1000);
    many_lives.push_back({first, first + static_cast<int>(next() % 3)});
  }
  const OffsetPlan random = plan_offsets(many, many_lives, 64);
  size_t unshared = 0;
  for (size_t i = 0; i < many.size(); ++i) {
    unshared += many[i];
    EXPECT_EQ(random.offset_of[i] % 64, 0u);
    EXPECT_LE(random.offset_of[i] + many[i], random.pool_bytes);
    for (size_t j = i + 1; j < many.size(); ++j) {
      const bool apart = random.offset_of[i] + many[i] <= random.offset_of[j] ||
                         random.offset_of[j] + many[j] <= random.offset_of[i];
      if (many_lives[i].overlaps(many_lives[j])) {
        EXPECT_TRUE(apart) << i << " and " << j;
      }
    }
  }
  EXPECT_GE(random.pool_bytes, peak_live_bytes(many, many_lives));
  EXPECT_LT(random.pool_bytes, unshared);
}

TEST(PlanSharing, RejectsMismatchedInput) {
  EXPECT_THROW(plan_sharing({1, 2}, {{0, 0}}), std::invalid_argument);
  EXPECT_THROW(plan_sharing({1}, {{2, 1}}), std::invalid_argument);
}

// Whether two arena buffers share memory, seen from the device: a fill of one shows in the other.
template <typename T>
bool aliased(Context& context, Buffer<T> a, Buffer<T> b) {
  a.fill(context.queue(), T(1));
  b.fill(context.queue(), T(2));
  return a.read(context.queue(), 1)[0] == T(2);
}

// Steps 0-2 with a buffer of each kind; `arena` is planned, not allocated.
struct SteppedPlan {
  BufferArena arena;
  BufferId<float> persistent, scratch0, result0, scratch1, scratch2;
  SteppedPlan() {
    persistent = arena.plan<float>("persistent", 10);  // before any step: the whole frame
    arena.begin_step(0);
    scratch0 = arena.plan<float>("scratch0", 100);
    result0 = arena.plan_output<float>("result0", 50);
    arena.begin_step(1);
    scratch1 = arena.plan<float>("scratch1", 100);
    arena.begin_step(2);
    scratch2 = arena.plan<float>("scratch2", 40);
  }
};

TEST(BufferArena, StepsSharePoolMemoryOutputsLiveIntoTheNextStep) {
  auto& context = test::context();
  SteppedPlan p;
  EXPECT_EQ(p.arena.planned_bytes(), (10u + 100 + 50 + 100 + 40) * 4);
  const size_t before = context.allocation_count();
  p.arena.allocate(context);
  EXPECT_EQ(context.allocation_count(), before + 2);  // the pool and the whole-frame buffer
  EXPECT_LT(p.arena.allocated_bytes(), p.arena.planned_bytes());
  EXPECT_TRUE(aliased(context, p.arena.get(p.scratch0), p.arena.get(p.scratch1)));
  EXPECT_FALSE(aliased(context, p.arena.get(p.result0), p.arena.get(p.scratch1)));
  EXPECT_FALSE(aliased(context, p.arena.get(p.persistent), p.arena.get(p.scratch2)));
  EXPECT_EQ(p.arena.get(p.scratch2).size(), 40u);  // the view keeps its own size
  const std::string report = p.arena.report();
  EXPECT_NE(report.find("pool of " + std::to_string(p.arena.allocated_bytes() - 40) + " bytes"),
            std::string::npos)
      << report;
  EXPECT_NE(report.find("200 bytes: result0 at"), std::string::npos) << report;
  EXPECT_NE(report.find("(steps 0-1)"), std::string::npos) << report;
  EXPECT_NE(report.find("(whole frame)"), std::string::npos) << report;
}

TEST(BufferArena, StepsShareWholeAllocationsWhereThePoolWouldBeTooLarge) {
  auto& context = test::context();
  SteppedPlan p;
  p.arena.limit_pool(100);
  const size_t before = context.allocation_count();
  p.arena.allocate(context);
  // scratch0 and scratch1 share one allocation; scratch2 (step 2) takes the smallest free one,
  // result0's (steps 0-1); persistent has its own.
  EXPECT_EQ(context.allocation_count(), before + 3);
  EXPECT_EQ(p.arena.allocated_bytes(), (100u + 50 + 10) * 4);
  EXPECT_EQ(p.arena.get(p.scratch0).cl()(), p.arena.get(p.scratch1).cl()());
  EXPECT_EQ(p.arena.get(p.result0).cl()(), p.arena.get(p.scratch2).cl()());
  EXPECT_NE(p.arena.get(p.result0).cl()(), p.arena.get(p.scratch1).cl()());
  EXPECT_NE(p.arena.get(p.persistent).cl()(), p.arena.get(p.scratch0).cl()());
  EXPECT_NE(p.arena.report().find("400 bytes: scratch0, scratch1\n"), std::string::npos);
  EXPECT_NE(p.arena.report().find("200 bytes: result0, scratch2\n"), std::string::npos);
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
  EXPECT_FALSE(aliased(context, kept.get(result), kept.get(late)));  // result lives to step 5

  BufferArena unshared;
  unshared.set_sharing(false);
  unshared.begin_step(0);
  const auto a = unshared.plan<float>("a", 10);
  unshared.begin_step(1);
  const auto b = unshared.plan<float>("b", 10);
  unshared.allocate(context);
  EXPECT_FALSE(aliased(context, unshared.get(a), unshared.get(b)));
  EXPECT_EQ(unshared.allocated_bytes(), unshared.planned_bytes());
  EXPECT_THROW(unshared.set_sharing(true), std::logic_error);
}

}  // namespace
}  // namespace cn3d::rt
