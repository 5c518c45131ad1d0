// A 64-bit digest of everything a Detection reports except its timing: the soak and the
// determinism checks compare frames and processes by it (equal digest: equal bits, with
// overwhelming probability; not a cryptographic hash).
#pragma once

#include <cstdint>
#include <string>

#include "host/network/network.h"

namespace cn3d {

uint64_t detection_digest(const Detection& detection);
// 16 lower-case hex digits.
std::string digest_hex(uint64_t digest);

}  // namespace cn3d
