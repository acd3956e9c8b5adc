// What vkdps sets in its process environment for Mesa's lavapipe before the driver loads
// (lavapipe reads both variables when an instance enumerates its devices):
//  - LP_NATIVE_VECTOR_WIDTH, the width lavapipe compiles shaders to, where the user has not
//    set it, on a CPU with AVX-512: for DPSNet's convolutions 512 bits under Mesa 22.x and 256
//    under later Mesa, whose code generation runs them slower and compiles them far slower at
//    512; for the classic and PatchMatch methods, whose kernels are bound by per-pixel gathers
//    and divergent branches, 256 under every Mesa, where they run faster than at 512
//    (bench/README.md). Telling the releases apart takes a throwaway instance.
//  - MESA_SHADER_CACHE_DIR, a folder per vector width under the user's cache root: Mesa 25's
//    lavapipe keys its on-disk cache without the width, and a process at one width then runs
//    code compiled at the other (wrong results, or a crash inside the compiled code).
#pragma once

#include <vulkan/vulkan.h>

#include <string>

namespace vkdps::vk {

// What a process mostly runs, which decides lavapipe's best vector width.
enum class LavapipeWorkload { Convolutions, Gathers };

// Sets both variables, once per process: the first call decides, later ones return at once
// (lavapipe reads them when it loads). Does nothing to a variable the user set, except that
// the cache folder gains the width as a subfolder.
void configure_lavapipe_environment(LavapipeWorkload workload);

// The shader cache folder for lavapipe at `width_bits` under `root` (MESA_SHADER_CACHE_DIR as
// the user set it, or the default cache root): root/vkdps-lavapipe-<width>.
std::string lavapipe_cache_folder(const std::string& root, int width_bits);

// lavapipe's vector width for a workload under a Mesa release on a CPU with AVX-512 (see above).
int preferred_lavapipe_width(int mesa_major, LavapipeWorkload workload);

// The Mesa major release of a lavapipe device from its VkPhysicalDeviceDriverProperties'
// driverID and driverInfo ("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)": lavapipe's driverVersion is
// always 1); 0 for any other driver.
int lavapipe_mesa_major(VkDriverId driver, const std::string& driver_info);

}  // namespace vkdps::vk
