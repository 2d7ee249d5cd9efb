// The names by which input files spell the measurement's enums: one table per enum, read by every
// file that takes it (shot.toml, scenes, SITE.toml) and named back in results. Internal to src/.
#pragma once

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/stages/fit.hpp"
#include "ejecta/stages/geometry.hpp"
#include "ejecta/stages/profile.hpp"
#include "ejecta/stages/spectrum.hpp"

namespace ejecta {

inline constexpr config::Name<Interpolation> kInterpolationNames[] = {
    {"cubic", Interpolation::Cubic},
    {"linear", Interpolation::Linear},
    {"nearest", Interpolation::Nearest},
    {"lanczos", Interpolation::Lanczos}};

inline constexpr config::Name<FitMethod> kFitMethodNames[] = {
    {"least_squares", FitMethod::LeastSquares},
    {"robust", FitMethod::Robust},
    {"log_linear", FitMethod::LogLinear},
    {"whittle", FitMethod::Whittle},
    {"weighted", FitMethod::Weighted}};

inline constexpr config::Name<Taper> kTaperNames[] = {{"none", Taper::None}, {"hann", Taper::Hann}};

inline constexpr config::Name<Projection> kProjectionNames[] = {
    {"orthographic", Projection::Orthographic}, {"perspective", Projection::Perspective}};

inline constexpr config::Name<BandNoise> kBandNoiseNames[] = {
    {"noise_band", BandNoise::NoiseBand}, {"rows", BandNoise::Rows}, {"psf", BandNoise::Psf}};

}  // namespace ejecta
