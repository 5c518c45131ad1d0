// Near-equality for device results against references: |a - b| <= abs_tol + rel_tol * |b|.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <span>
#include <string>

namespace cn3d::test {

struct Tolerance {
  double abs;
  double rel;
};

// Passes if every element is within tolerance; otherwise reports the count of mismatches and
// the worst one (index, values).
inline ::testing::AssertionResult all_near(std::span<const float> actual,
                                           std::span<const float> expected, Tolerance tol) {
  if (actual.size() != expected.size())
    return ::testing::AssertionFailure()
           << "size " << actual.size() << " != expected " << expected.size();
  size_t bad = 0, worst = 0;
  double worst_excess = -1.0;
  for (size_t i = 0; i < actual.size(); ++i) {
    const double a = actual[i], e = expected[i];
    const double limit = tol.abs + tol.rel * std::abs(e);
    const double diff = std::abs(a - e);
    if (!(diff <= limit)) {  // also catches NaN
      ++bad;
      if (!(diff - limit <= worst_excess)) {
        worst_excess = std::isnan(diff) ? INFINITY : diff - limit;
        worst = i;
      }
    }
  }
  if (bad == 0) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure()
         << bad << " of " << actual.size() << " values outside abs " << tol.abs << " + rel "
         << tol.rel << "; worst at " << worst << ": " << actual[worst] << " vs expected "
         << expected[worst];
}

}  // namespace cn3d::test
