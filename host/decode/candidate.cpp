#include "host/decode/candidate.h"

#include <algorithm>

namespace cn3d {

void keep_top_k(std::vector<Candidate>& candidates, int k) {
  const size_t keep = std::min(candidates.size(), static_cast<size_t>(std::max(k, 0)));
  // nth_element + sort of the kept part: linear in the candidate count, which can reach tens of
  // thousands on a flat or noisy map, while only k are ever returned.
  if (keep < candidates.size()) {
    std::nth_element(candidates.begin(), candidates.begin() + static_cast<std::ptrdiff_t>(keep),
                     candidates.end(), candidate_before);
    candidates.resize(keep);
  }
  std::sort(candidates.begin(), candidates.end(), candidate_before);
}

}  // namespace cn3d
