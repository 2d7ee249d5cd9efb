// Text for messages, CSV cells, tables and pages: one line, the shortest exact form of a number,
// CSV quoting, base64. Every layer's messages use these, so they sit in core.
#pragma once

#include <optional>
#include <string>

namespace ejecta {

// `text` on one line: line breaks and tabs become spaces, trailing spaces go (for messages and
// CSV cells, which must never span lines).
std::string one_line(std::string text);

// Shortest text that reads back as the same double ("0.1", "1e-300"): messages, CSV, tables.
std::string format_number(double value);

// `value` with `digits` significant digits in the stream's general format ("0.0606", "1e-05"):
// messages and comments that need a short, not an exact, number.
std::string format_significant(double value, int digits = 6);

// A CSV field: quoted (with doubled quotes) when it holds a comma, quote or line break.
std::string csv_field(const std::string& text);

// A CSV number: empty when absent or not finite, else format_number.
std::string csv_number(const std::optional<double>& value);

// Standard base64 (RFC 4648, with padding): images embedded in self-contained pages.
std::string base64_encode(const std::string& bytes);

}  // namespace ejecta
