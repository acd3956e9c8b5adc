// What vkdps sets in its process environment for Mesa's lavapipe before the driver loads
// (lavapipe reads both variables when an instance enumerates its devices):
//  - LP_NATIVE_VECTOR_WIDTH, the width lavapipe compiles shaders to, where the user has not
//    set it: 512 bits on a CPU with AVX-512 under Mesa 22.x, 256 under later Mesa, whose
//    code generation runs vkdps's kernels slower and compiles them far slower at 512
//    (bench/README.md, "Issue 40"). Telling the two apart takes a throwaway instance.
//  - MESA_SHADER_CACHE_DIR, a folder per vector width under the user's cache root: Mesa 25's
//    lavapipe keys its on-disk cache without the width, and a process at one width then runs
//    code compiled at the other (wrong results, or a crash inside the compiled code).
#pragma once

#include <vulkan/vulkan.h>

#include <string>

namespace vkdps::vk {

// Sets both variables, once per process (later calls return at once). Does nothing to a
// variable the user set, except that the cache folder gains the width as a subfolder.
void configure_lavapipe_environment();

// The shader cache folder for lavapipe at `width_bits` under `root` (MESA_SHADER_CACHE_DIR as
// the user set it, or the default cache root): root/vkdps-lavapipe-<width>.
std::string lavapipe_cache_folder(const std::string& root, int width_bits);

// lavapipe's vector width for a Mesa release on a CPU with AVX-512 (see above).
int preferred_lavapipe_width(int mesa_major);

// The Mesa major release of a lavapipe device from its VkPhysicalDeviceDriverProperties'
// driverID and driverInfo ("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)": lavapipe's driverVersion is
// always 1); 0 for any other driver.
int lavapipe_mesa_major(VkDriverId driver, const std::string& driver_info);

}  // namespace vkdps::vk
