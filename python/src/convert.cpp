#include "convert.hpp"

#include <cstdint>
#include <cstring>
#include <vector>

#include "ejecta/core/error.hpp"

namespace ejecta::python {

namespace {

std::string type_name(const py::handle& value) {
  return py::str(py::type::handle_of(value).attr("__name__"));
}

std::unique_ptr<toml::node> to_node(const py::handle& value, const std::string& origin,
                                    const std::string& key);

// How a key is named in messages, as the config reader names it: "name" at the top level,
// "[camera]" and "[[lines]]" for a table and an array of tables there, "[camera].mm_per_px"
// inside them.
std::string key_label(const std::string& table, const std::string& name, const py::handle& value) {
  if (!table.empty()) return table + "." + name;
  if (py::isinstance<py::dict>(value)) return "[" + name + "]";
  if (py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value)) {
    bool tables = py::len(value) > 0;
    for (const py::handle item : value) tables = tables && py::isinstance<py::dict>(item);
    if (tables) return "[[" + name + "]]";
  }
  return name;
}

toml::table to_table(const py::dict& values, const std::string& origin, const std::string& key) {
  toml::table table;
  for (const auto& [k, v] : values) {
    if (!py::isinstance<py::str>(k)) {
      throw InputError(origin + ": " + (key.empty() ? std::string("keys") : key) +
                       ": keys must be strings, got a Python " + type_name(k));
    }
    const std::string name = py::cast<std::string>(k);
    if (v.is_none()) continue;  // absent, as a key not written in the file
    auto node = to_node(v, origin, key_label(key, name, v));
    table.insert(name, std::move(*node));
  }
  return table;
}

std::unique_ptr<toml::node> to_node(const py::handle& value, const std::string& origin,
                                    const std::string& key) {
  // numpy scalars and arrays first: item() / tolist() give the Python value they hold.
  const py::module_ np = py::module_::import("numpy");
  if (py::isinstance(value, np.attr("ndarray")))
    return to_node(value.attr("tolist")(), origin, key);
  if (py::isinstance(value, np.attr("generic"))) return to_node(value.attr("item")(), origin, key);
  if (py::isinstance<py::bool_>(value))
    return std::make_unique<toml::value<bool>>(value.cast<bool>());
  if (py::isinstance<py::int_>(value)) {
    try {
      return std::make_unique<toml::value<std::int64_t>>(value.cast<std::int64_t>());
    } catch (const py::cast_error&) {
      throw InputError(origin + ": " + key + ": integer out of range");
    }
  }
  if (py::isinstance<py::float_>(value))
    return std::make_unique<toml::value<double>>(value.cast<double>());
  if (py::isinstance<py::str>(value))
    return std::make_unique<toml::value<std::string>>(value.cast<std::string>());
  if (py::hasattr(value, "__fspath__")) {
    return std::make_unique<toml::value<std::string>>(
        py::str(py::module_::import("os").attr("fspath")(value)).cast<std::string>());
  }
  if (py::isinstance<py::dict>(value))
    return std::make_unique<toml::table>(
        to_table(py::reinterpret_borrow<py::dict>(value), origin, key));
  if (py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value)) {
    auto array = std::make_unique<toml::array>();
    std::size_t i = 0;
    for (const py::handle item : value) {
      const std::string where = key + "[" + std::to_string(++i) + "]";  // 1-based, as config
      if (item.is_none()) throw InputError(origin + ": " + where + ": None is not a value");
      auto node = to_node(item, origin, where);
      array->push_back(std::move(*node));
    }
    return array;
  }
  throw InputError(origin + ": " + key + ": cannot be given as a Python " + type_name(value));
}

}  // namespace

toml::table to_toml_table(const py::dict& values, const std::string& origin) {
  return to_table(values, origin, "");
}

py::array mat_to_array(const cv::Mat& mat) {
  py::dtype dtype;
  switch (mat.depth()) {
    case CV_8U:
      dtype = py::dtype::of<std::uint8_t>();
      break;
    case CV_16U:
      dtype = py::dtype::of<std::uint16_t>();
      break;
    case CV_32F:
      dtype = py::dtype::of<float>();
      break;
    case CV_64F:
      dtype = py::dtype::of<double>();
      break;
    default:
      throw std::logic_error("mat_to_array: unexpected depth");
  }
  std::vector<py::ssize_t> shape{mat.rows, mat.cols};
  if (mat.channels() > 1) shape.push_back(mat.channels());
  py::array out(dtype, shape);
  const std::size_t row_bytes = mat.cols * mat.elemSize();
  auto* dst = static_cast<char*>(out.mutable_data());
  for (int r = 0; r < mat.rows; ++r) std::memcpy(dst + r * row_bytes, mat.ptr(r), row_bytes);
  return out;
}

py::object json_to_python(const nlohmann::json& value) {
  switch (value.type()) {
    case nlohmann::json::value_t::null:
      return py::none();
    case nlohmann::json::value_t::boolean:
      return py::bool_(value.get<bool>());
    case nlohmann::json::value_t::number_integer:
      return py::int_(value.get<std::int64_t>());
    case nlohmann::json::value_t::number_unsigned:
      return py::int_(value.get<std::uint64_t>());
    case nlohmann::json::value_t::number_float:
      return py::float_(value.get<double>());
    case nlohmann::json::value_t::string:
      return py::str(value.get<std::string>());
    case nlohmann::json::value_t::array: {
      py::list list;
      for (const auto& item : value) list.append(json_to_python(item));
      return list;
    }
    case nlohmann::json::value_t::object: {
      py::dict dict;
      for (const auto& [k, v] : value.items()) dict[py::str(k)] = json_to_python(v);
      return dict;
    }
    default:
      return py::none();
  }
}

}  // namespace ejecta::python
