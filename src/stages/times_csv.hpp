// Reading a folder's times.csv (frames.cpp's image-folder source); internal to the stages.
#pragma once

#include <filesystem>
#include <vector>

namespace ejecta {

// One time (ms) per frame of `files` (natural order), from `csv` (format in frames.hpp). Throws
// InputError naming the file and line of what is wrong: a row that is not a time, a missing or
// second row for a frame, times that do not increase.
std::vector<double> read_times_csv(const std::filesystem::path& csv,
                                   const std::vector<std::filesystem::path>& files);

}  // namespace ejecta
