// Conversions between Python values and the library's: keyword arguments to the TOML table the
// one config reader checks (config.hpp), cv::Mat to numpy arrays, nlohmann::json to Python.
#pragma once

#include <string>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <toml++/toml.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

namespace ejecta::python {

namespace py = pybind11;

// A dict of shot.toml's tables (str keys; values bool, int, float, str, os.PathLike, numpy
// scalars and arrays, lists, dicts; None leaves a key out) as a TOML table. A value of another
// type is an InputError "ORIGIN: KEY: cannot be given as a Python TYPE".
toml::table to_toml_table(const py::dict& values, const std::string& origin);

// A copy of `mat` as a numpy array (H, W) or (H, W, C) of its own depth.
py::array mat_to_array(const cv::Mat& mat);

// A JSON value as Python objects (dict, list, float, int, str, bool, None).
py::object json_to_python(const nlohmann::json& value);

}  // namespace ejecta::python
