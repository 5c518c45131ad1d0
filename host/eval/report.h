// The evaluation's two outputs: the text table the Python port prints (AP|R11 and AP|R40 per
// class, threshold set and difficulty) and a JSON document with every number.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "host/eval/kitti_eval.h"

namespace cn3d::eval {

std::string format_table(const Result& result);

nlohmann::json to_json(const Result& result);

}  // namespace cn3d::eval
