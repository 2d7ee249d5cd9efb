// JSON values for the outputs: a number that could not be computed is null, never NaN or
// Infinity, and an empty text is null (docs/results.md). One place for every writer; Json is
// nlohmann::json, or nlohmann::ordered_json for files whose keys keep their written order.
#pragma once

#include <cmath>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

namespace ejecta {

template <typename Json = nlohmann::json>
Json finite_or_null(double value) {
  return std::isfinite(value) ? Json(value) : Json(nullptr);
}

template <typename Json = nlohmann::json>
Json finite_or_null(const std::optional<double>& value) {
  return value ? finite_or_null<Json>(*value) : Json(nullptr);
}

template <typename Json = nlohmann::json>
Json text_or_null(const std::string& text) {
  return text.empty() ? Json(nullptr) : Json(text);
}

}  // namespace ejecta
