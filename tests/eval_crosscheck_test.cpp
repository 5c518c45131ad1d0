// The evaluator against numbers recorded from the common Python port (OpenPCDet's
// kitti_object_eval_python, do_eval with its two threshold sets, its CUDA rotated IoU run by
// numba's CUDA simulator) on a synthetic set written by tools/eval_crosscheck.py (make --frames 80
// --seed 7): 80 frames, 508 ground-truth rows, 537 detections with jitter, misses, duplicates,
// relabelled neighbours, false positives and detections inside DontCare regions. The port's
// 144 numbers (3 classes x 2 sets x bbox/bev/3d/aos x 3 difficulties x R11/R40) are in
// tests/data/eval_crosscheck/port_ap.json; docs/evaluation.md describes the run.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "host/eval/kitti_eval.h"
#include "host/eval/report.h"

namespace cn3d::eval {
namespace {

const std::filesystem::path kData = CN3D_EVAL_TEST_DATA_DIR;

// "ID <label line>" rows into the frames they name.
void read_rows(const std::filesystem::path& path, std::map<std::string, Frame>& frames,
               bool detections) {
  std::ifstream in(path);
  ASSERT_TRUE(in) << path;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const size_t space = line.find(' ');
    ASSERT_NE(space, std::string::npos) << path << ":" << number;
    const std::string id = line.substr(0, space);
    ASSERT_TRUE(frames.count(id)) << id;
    auto object =
        kitti::parse_line(line.substr(space + 1), path.string() + ":" + std::to_string(number));
    (detections ? frames[id].detections : frames[id].ground_truth).push_back(std::move(object));
  }
}

TEST(EvalCrossCheck, MatchesThePythonPortOnARecordedSet) {
  std::map<std::string, Frame> by_id;
  std::ifstream list(kData / "frames.txt");
  for (std::string id; list >> id;) by_id[id].id = id;
  ASSERT_EQ(by_id.size(), 80u);
  read_rows(kData / "ground_truth.txt", by_id, false);
  read_rows(kData / "detections.txt", by_id, true);
  std::vector<Frame> frames;
  for (auto& [id, frame] : by_id) frames.push_back(std::move(frame));

  const Result result = evaluate(frames, {"Car", "Pedestrian", "Cyclist"});
  ASSERT_TRUE(result.aos);
  const auto ours = to_json(result);
  std::ifstream expected_file(kData / "port_ap.json");
  ASSERT_TRUE(expected_file);
  const auto expected = nlohmann::json::parse(expected_file);
  ASSERT_EQ(expected.size(), 144u);
  int compared = 0;
  for (const auto& [key, value] : expected.items()) {
    // "Car/official/bev/moderate/r40"
    std::vector<std::string> part;
    for (size_t start = 0, end; start <= key.size(); start = end + 1) {
      end = std::min(key.find('/', start), key.size());
      part.push_back(key.substr(start, end - start));
    }
    ASSERT_EQ(part.size(), 5u) << key;
    const int difficulty = part[3] == "easy" ? 0 : part[3] == "moderate" ? 1 : 2;
    const double ap = ours["classes"][part[0]][part[1]][part[2]]["ap_" + part[4]][difficulty];
    // Bit-identical when recorded; the tolerance only allows for another libm's cos.
    EXPECT_NEAR(ap, value.get<double>(), 1e-9) << key;
    ++compared;
  }
  EXPECT_EQ(compared, 144);
}

}  // namespace
}  // namespace cn3d::eval
