// Phantom .cine files (Vision Research): the cameras' own format, read frame by frame.
#pragma once

#include <filesystem>
#include <memory>

#include "ejecta/frames.hpp"

namespace ejecta {

// Opens a .cine file as a FrameSource. Throws InputError naming the file for anything that is not
// a readable monochrome .cine (colour files are refused).
std::unique_ptr<FrameSource> open_cine(const std::filesystem::path& path);

}  // namespace ejecta
