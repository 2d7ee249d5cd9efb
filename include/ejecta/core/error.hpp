// Errors that reach the user.
//
// Bad input (an unreadable frame, a mistyped key, a line outside the image) is reported by
// throwing InputError with ONE line that names the file (and the key or frame) and says what is
// wrong. The CLI prints what() to stderr and exits with status 2. Numerical outcomes (a fit that
// failed, a spectrum without signal) are never exceptions: they are statuses in result structs.
#pragma once

#include <stdexcept>
#include <string>

namespace ejecta {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace ejecta
