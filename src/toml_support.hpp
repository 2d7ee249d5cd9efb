// Shared by the project's TOML readers (shot.toml, SITE.toml, ...): how a value's type is named in
// error messages. Internal to src/.
#pragma once

#include <string>

#include <toml++/toml.h>

namespace ejecta {

// "a string", "an integer", ... as the user wrote it in TOML.
inline std::string toml_type_phrase(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::array: return "an array";
    case toml::node_type::table: return "a table";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    default: return "nothing";
  }
}

}  // namespace ejecta
