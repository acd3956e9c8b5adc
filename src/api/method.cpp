// parse_method and method_name (vkdps.hpp): the methods' names, apart from the
// estimator so that the readers of files that name a method (reconstruct.json)
// link them without the device code, as the fuzz targets do.
#include "vkdps/vkdps.hpp"

namespace vkdps {

Method parse_method(const std::string& name) {
  if (name == "dpsnet") return Method::Dpsnet;
  if (name == "classic") return Method::Classic;
  if (name == "patchmatch") return Method::PatchMatch;
  throw Error(ErrorCode::InvalidArgument, "unknown method '" + name + "': dpsnet, classic or patchmatch");
}

const char* method_name(Method method) {
  switch (method) {
    case Method::Dpsnet:
      return "dpsnet";
    case Method::Classic:
      return "classic";
    case Method::PatchMatch:
      return "patchmatch";
  }
  throw Error(ErrorCode::InvalidArgument, "method_name: not a vkdps::Method");
}

}  // namespace vkdps
