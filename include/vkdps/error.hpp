// Errors raised by vkdps. Every failure surfaces as vkdps::Error carrying a
// code a program can branch on and a message a person can act on.
#pragma once

#include <stdexcept>
#include <string>

namespace vkdps {

enum class ErrorCode {
  InvalidArgument,  // a value passed by the caller is out of range or malformed
  InvalidInput,     // a file (image, camera, pose, weights) is unreadable or malformed
  NoDevice,         // no Vulkan device, or none matching the selection
  OutOfMemory,      // host or device memory exhausted
  DeviceLost,       // the driver reported VK_ERROR_DEVICE_LOST
  LimitExceeded,    // a device limit (binding range, workgroup count, heap) is too small
  Vulkan,           // any other Vulkan failure
  Validation,       // the validation layer reported a problem (tests only)
  Io,               // a file could not be written
};

const char* to_string(ErrorCode code);

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace vkdps
