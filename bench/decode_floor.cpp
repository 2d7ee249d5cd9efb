// The floor under `ejecta analyse`: a process that only decodes a folder of frames with OpenCV
// (cv::imread of each file, nothing else) and links nothing but OpenCV's core and imgcodecs.
// bench/process_floor.sh times it against the analysis of the same frames.
//   build/bench/decode_floor FOLDER
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: decode_floor FOLDER\n");
    return 2;
  }
  namespace fs = std::filesystem;
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(argv[1], ec)) {
    const std::string ext = entry.path().extension().string();
    if (ext == ".png" || ext == ".tif" || ext == ".tiff" || ext == ".bmp" || ext == ".jpg")
      files.push_back(entry.path());
  }
  if (ec || files.empty()) {
    std::fprintf(stderr, "decode_floor: %s: no image files\n", argv[1]);
    return 2;
  }
  std::sort(files.begin(), files.end());
  double sink = 0.0;
  for (const fs::path& f : files) {
    const cv::Mat m = cv::imread(f.string(), cv::IMREAD_UNCHANGED);
    if (m.empty()) {
      std::fprintf(stderr, "decode_floor: %s: cannot decode\n", f.c_str());
      return 2;
    }
    sink += m.depth() == CV_8U ? m.at<unsigned char>(0, 0) : m.at<unsigned short>(0, 0);
  }
  std::printf("%zu frames, checksum %.0f\n", files.size(), sink);
  return 0;
}
