// What the analysis costs beyond decoding the frames, on the shipped default shot.
//
// Prints a table first: decode-only vs the whole analysis, alternated and repeated so both see the
// same machine noise, medians and their ratio. Then Google Benchmark's per-stage timings.
//   build/bench/analysis_bench [--repeats N] [SHOT.toml] [benchmark flags]
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/fit.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/geometry.hpp"
#include "ejecta/stages/profile.hpp"
#include "ejecta/stages/spectrum.hpp"

using namespace ejecta;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Decoding as the analysis does it: open, read every frame, convert to float grey.
double decode_only(const Shot& shot) {
  auto t0 = std::chrono::steady_clock::now();
  auto frames = open_frames(shot.source);
  double sink = 0.0;
  for (std::size_t i = 0; i < frames->size(); ++i) sink += to_grey(frames->read(i)).at<float>(0, 0);
  benchmark::DoNotOptimize(sink);
  return seconds_since(t0);
}

double analyse(const Shot& shot) {
  auto t0 = std::chrono::steady_clock::now();
  auto result = analyse_shot(shot);
  benchmark::DoNotOptimize(result.lines.size());
  return seconds_since(t0);
}

void side_by_side(const std::string& shot_path, int repeats) {
  Shot shot = load_shot(shot_path);
  const auto n = open_frames(shot.source)->size();
  std::vector<double> dec, ana;
  decode_only(shot);  // warm the page cache
  for (int i = 0; i < repeats; ++i) {
    dec.push_back(decode_only(shot));
    ana.push_back(analyse(shot));
  }
  const double d = median(dec), a = median(ana);
  std::printf("\nDefault shot %s: %zu frames, %d repeats (alternated), medians\n", shot_path.c_str(), n, repeats);
  std::printf("| %-28s | %10s | %10s |\n", "process", "wall ms", "frames/s");
  std::printf("|------------------------------|------------|------------|\n");
  std::printf("| %-28s | %10.2f | %10.0f |\n", "decode only (read + to_grey)", 1e3 * d, n / d);
  std::printf("| %-28s | %10.2f | %10.0f |\n", "analyse (decode included)", 1e3 * a, n / a);
  std::printf("| %-28s | %10.2f | %10s |\n", "analysis beyond decoding", 1e3 * (a - d), "");
  std::printf("ratio analyse / decode = %.3f; (analyse - decode) / decode = %.3f\n\n", a / d, (a - d) / d);
}

std::vector<double> pattern(int n) {
  std::mt19937 rng(1);
  std::normal_distribution<double> g;
  std::vector<double> x(n);
  for (auto& v : x) v = 100.0 + g(rng);
  return x;
}

void BM_PowerSpectrum128(benchmark::State& state) {
  auto x = pattern(128);
  for (auto _ : state) benchmark::DoNotOptimize(power_spectrum(x));
}
BENCHMARK(BM_PowerSpectrum128);

void BM_FitGaussian(benchmark::State& state) {
  std::vector<double> k, p;
  std::mt19937 rng(2);
  std::normal_distribution<double> g(0.0, 0.02);
  for (int n = 10; n <= 48; ++n) {
    k.push_back(n / 163.0);
    p.push_back(std::exp(-92.16 * k.back() * k.back()) + g(rng));
  }
  for (auto _ : state) benchmark::DoNotOptimize(fit_gaussian(k, p));
}
BENCHMARK(BM_FitGaussian);

void BM_MapToArc128(benchmark::State& state) {
  Camera cam;
  cam.mm_per_px = 1.27;
  cam.impact_px = {200, 230};
  Cone cone{140.0, 101.6, M_PI / 4};
  auto s = line_samples({136, 150}, {263, 150}, 128);
  for (auto _ : state) benchmark::DoNotOptimize(map_to_arc(cam, cone, s));
}
BENCHMARK(BM_MapToArc128);

void BM_SampleAndResample128(benchmark::State& state) {
  cv::Mat img(300, 400, CV_32F);
  cv::randu(img, 0.0f, 4095.0f);
  auto pos = line_samples({136.3, 150}, {263.3, 150}, 128);
  std::vector<double> s(128);
  for (int j = 0; j < 128; ++j) s[j] = 140.0 * std::asin((pos[j].x - 200) * 1.27 / 140.0);
  for (auto _ : state) {
    auto v = sample_image(img, pos, Interpolation::Cubic);
    benchmark::DoNotOptimize(resample_even(s, v, 128, Interpolation::Cubic));
  }
}
BENCHMARK(BM_SampleAndResample128);

}  // namespace

int main(int argc, char** argv) {
  std::string shot = std::string(EJECTA_SOURCE_DIR) + "/data_synthetic/default/shot.toml";
  int repeats = 11;
  std::vector<char*> rest{argv[0]};
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--repeats") && i + 1 < argc) repeats = std::max(1, std::atoi(argv[++i]));
    else if (std::strncmp(argv[i], "--", 2) != 0) shot = argv[i];
    else rest.push_back(argv[i]);
  }
  try {
    side_by_side(shot, repeats);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "analysis_bench: %s\n", e.what());
    return 2;
  }
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
