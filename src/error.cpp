#include "vkdps/error.hpp"

namespace vkdps {

const char* to_string(ErrorCode code) {
  switch (code) {
    case ErrorCode::InvalidArgument:
      return "invalid argument";
    case ErrorCode::InvalidInput:
      return "invalid input";
    case ErrorCode::NoDevice:
      return "no device";
    case ErrorCode::OutOfMemory:
      return "out of memory";
    case ErrorCode::DeviceLost:
      return "device lost";
    case ErrorCode::LimitExceeded:
      return "limit exceeded";
    case ErrorCode::Vulkan:
      return "Vulkan error";
    case ErrorCode::Validation:
      return "validation error";
    case ErrorCode::Io:
      return "I/O error";
  }
  return "unknown error";
}

}  // namespace vkdps
