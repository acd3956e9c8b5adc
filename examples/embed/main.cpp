// examples/embed: an application with its own Vulkan instance, device and
// queue hands its images to vkdps and gets the depth back in its own image.
//
//   embed WEIGHTS.vkdpsw
//
// It plays the application end to end: creates the instance and device,
// uploads a reference and a source image into its own RGBA8 VkImages, lets
// vkdps record DPSNet into its command buffer with the depth written to its
// own R32_SFLOAT VkImage, submits that command buffer itself, reads the image
// back, and checks the result equals vkdps's host-memory path bit for bit
// (and the asynchronous submit() path, and inputs and depth in the
// application's VkBuffers, too), masked and with raw_depth.
#include <vkdps/vkdps.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

void check(VkResult result, const char* what) {
  if (result != VK_SUCCESS) throw std::runtime_error(std::string(what) + " failed: " + std::to_string(result));
}

// The application's own Vulkan objects; the example's only state.
struct App {
  VkInstance instance = VK_NULL_HANDLE;
  VkPhysicalDevice physical = VK_NULL_HANDLE;
  VkDevice device = VK_NULL_HANDLE;
  VkQueue queue = VK_NULL_HANDLE;
  uint32_t family = 0;
  VkCommandPool pool = VK_NULL_HANDLE;
  VkPhysicalDeviceMemoryProperties memory{};

  uint32_t memory_type(uint32_t bits, VkMemoryPropertyFlags flags) const {
    for (uint32_t i = 0; i < memory.memoryTypeCount; ++i)
      if ((bits & (1u << i)) && (memory.memoryTypes[i].propertyFlags & flags) == flags) return i;
    throw std::runtime_error("no memory type");
  }
  VkDeviceMemory allocate(VkMemoryRequirements req, VkMemoryPropertyFlags flags) const {
    VkMemoryAllocateInfo info{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    info.allocationSize = req.size;
    info.memoryTypeIndex = memory_type(req.memoryTypeBits, flags);
    VkDeviceMemory mem;
    check(vkAllocateMemory(device, &info, nullptr, &mem), "vkAllocateMemory");
    return mem;
  }
  VkCommandBuffer begin_commands() const {
    VkCommandBufferAllocateInfo alloc{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    alloc.commandPool = pool;
    alloc.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    alloc.commandBufferCount = 1;
    VkCommandBuffer cmd;
    check(vkAllocateCommandBuffers(device, &alloc, &cmd), "vkAllocateCommandBuffers");
    VkCommandBufferBeginInfo begin{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    begin.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
    check(vkBeginCommandBuffer(cmd, &begin), "vkBeginCommandBuffer");
    return cmd;
  }
  void submit_and_wait(VkCommandBuffer cmd) const {
    check(vkEndCommandBuffer(cmd), "vkEndCommandBuffer");
    VkFenceCreateInfo fence_info{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    VkFence fence;
    check(vkCreateFence(device, &fence_info, nullptr, &fence), "vkCreateFence");
    VkSubmitInfo submit{VK_STRUCTURE_TYPE_SUBMIT_INFO};
    submit.commandBufferCount = 1;
    submit.pCommandBuffers = &cmd;
    check(vkQueueSubmit(queue, 1, &submit, fence), "vkQueueSubmit");
    check(vkWaitForFences(device, 1, &fence, VK_TRUE, UINT64_MAX), "vkWaitForFences");
    vkDestroyFence(device, fence, nullptr);
    vkFreeCommandBuffers(device, pool, 1, &cmd);
  }
};

struct HostBuffer {
  VkBuffer buffer = VK_NULL_HANDLE;
  VkDeviceMemory memory = VK_NULL_HANDLE;
  void* mapped = nullptr;
};

HostBuffer make_host_buffer(const App& app, VkDeviceSize size) {
  HostBuffer b;
  VkBufferCreateInfo info{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  info.size = size;
  info.usage = VK_BUFFER_USAGE_TRANSFER_SRC_BIT | VK_BUFFER_USAGE_TRANSFER_DST_BIT;
  check(vkCreateBuffer(app.device, &info, nullptr, &b.buffer), "vkCreateBuffer");
  VkMemoryRequirements req;
  vkGetBufferMemoryRequirements(app.device, b.buffer, &req);
  b.memory = app.allocate(req, VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
  check(vkBindBufferMemory(app.device, b.buffer, b.memory, 0), "vkBindBufferMemory");
  check(vkMapMemory(app.device, b.memory, 0, VK_WHOLE_SIZE, 0, &b.mapped), "vkMapMemory");
  return b;
}

void destroy(const App& app, HostBuffer& b) {
  vkDestroyBuffer(app.device, b.buffer, nullptr);
  vkFreeMemory(app.device, b.memory, nullptr);
}

struct Image {
  VkImage image = VK_NULL_HANDLE;
  VkDeviceMemory memory = VK_NULL_HANDLE;
};

Image make_image(const App& app, VkFormat format, int w, int h) {
  Image img;
  VkImageCreateInfo info{VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO};
  info.imageType = VK_IMAGE_TYPE_2D;
  info.format = format;
  info.extent = {static_cast<uint32_t>(w), static_cast<uint32_t>(h), 1};
  info.mipLevels = 1;
  info.arrayLayers = 1;
  info.samples = VK_SAMPLE_COUNT_1_BIT;
  info.tiling = VK_IMAGE_TILING_OPTIMAL;
  info.usage = VK_IMAGE_USAGE_TRANSFER_SRC_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT | VK_IMAGE_USAGE_SAMPLED_BIT;
  info.initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
  check(vkCreateImage(app.device, &info, nullptr, &img.image), "vkCreateImage");
  VkMemoryRequirements req;
  vkGetImageMemoryRequirements(app.device, img.image, &req);
  img.memory = app.allocate(req, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
  check(vkBindImageMemory(app.device, img.image, img.memory, 0), "vkBindImageMemory");
  return img;
}

void transition(VkCommandBuffer cmd, VkImage image, VkImageLayout from, VkImageLayout to, VkAccessFlags src_access,
                VkAccessFlags dst_access) {
  VkImageMemoryBarrier barrier{VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
  barrier.srcAccessMask = src_access;
  barrier.dstAccessMask = dst_access;
  barrier.oldLayout = from;
  barrier.newLayout = to;
  barrier.srcQueueFamilyIndex = barrier.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
  barrier.image = image;
  barrier.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
  vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT | VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT,
                       VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 0, nullptr, 0, nullptr, 1, &barrier);
}

App create_app() {
  App app;
  VkApplicationInfo app_info{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app_info.apiVersion = VK_API_VERSION_1_1;  // the least vkdps needs (vkdps.hpp, ExternalVulkan)
  VkInstanceCreateInfo info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  info.pApplicationInfo = &app_info;
  const char* validation = "VK_LAYER_KHRONOS_validation";
  const char* env = std::getenv("VKDPS_VALIDATION");
  if (env && std::string(env) == "1") {
    info.enabledLayerCount = 1;
    info.ppEnabledLayerNames = &validation;
  }
  check(vkCreateInstance(&info, nullptr, &app.instance), "vkCreateInstance");
  uint32_t count = 0;
  vkEnumeratePhysicalDevices(app.instance, &count, nullptr);
  std::vector<VkPhysicalDevice> devices(count);
  vkEnumeratePhysicalDevices(app.instance, &count, devices.data());
  if (devices.empty()) throw std::runtime_error("no Vulkan device");
  app.physical = devices[0];
  const char* wanted = std::getenv("VKDPS_DEVICE");
  for (auto d : devices) {
    VkPhysicalDeviceProperties p;
    vkGetPhysicalDeviceProperties(d, &p);
    if (wanted && std::strstr(p.deviceName, wanted)) app.physical = d;
  }
  vkGetPhysicalDeviceMemoryProperties(app.physical, &app.memory);
  uint32_t families = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(app.physical, &families, nullptr);
  std::vector<VkQueueFamilyProperties> props(families);
  vkGetPhysicalDeviceQueueFamilyProperties(app.physical, &families, props.data());
  while (app.family < families && !(props[app.family].queueFlags & VK_QUEUE_COMPUTE_BIT)) ++app.family;
  float priority = 1.0f;
  VkDeviceQueueCreateInfo queue_info{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  queue_info.queueFamilyIndex = app.family;
  queue_info.queueCount = 1;
  queue_info.pQueuePriorities = &priority;
  VkDeviceCreateInfo device_info{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  device_info.queueCreateInfoCount = 1;
  device_info.pQueueCreateInfos = &queue_info;
  check(vkCreateDevice(app.physical, &device_info, nullptr, &app.device), "vkCreateDevice");
  vkGetDeviceQueue(app.device, app.family, 0, &app.queue);
  VkCommandPoolCreateInfo pool_info{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pool_info.queueFamilyIndex = app.family;
  check(vkCreateCommandPool(app.device, &pool_info, nullptr, &app.pool), "vkCreateCommandPool");
  return app;
}

// Bit for bit: a NaN left in the application's buffer differs from any depth.
bool differs(float a, float b) { return std::memcmp(&a, &b, sizeof a) != 0; }

std::vector<uint8_t> synthetic_rgb(int w, int h, double shift) {
  std::vector<uint8_t> rgb(static_cast<size_t>(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        double u = x + shift;
        rgb[(static_cast<size_t>(y) * w + x) * 3 + c] = static_cast<uint8_t>(
            128 + 50 * std::sin(0.37 * u + c) * std::cos(0.23 * y) + 40 * std::sin(0.113 * u + 0.071 * y + 1));
      }
  return rgb;
}

}  // namespace

int main(int argc, char** argv) {
  const bool help = argc == 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0);
  if (argc != 2 || help) {
    std::fprintf(help ? stdout : stderr,
                 "usage: embed WEIGHTS.vkdpsw\n"
                 "Runs DPSNet inside an application's own Vulkan device on synthetic RGBA8 images\n"
                 "(make weights with `vkdps make-weights --random FILE`).\n");
    return help ? 0 : 2;
  }
  try {
    const int w = 160, h = 128;
    App app = create_app();

    // The application's images: RGBA8 inputs, an R32_SFLOAT depth output.
    std::vector<std::vector<uint8_t>> rgb = {synthetic_rgb(w, h, 0.0), synthetic_rgb(w, h, 6.0)};
    Image inputs[2] = {make_image(app, VK_FORMAT_R8G8B8A8_UNORM, w, h),
                       make_image(app, VK_FORMAT_R8G8B8A8_UNORM, w, h)};
    Image depth_image = make_image(app, VK_FORMAT_R32_SFLOAT, w, h);
    HostBuffer staging = make_host_buffer(app, static_cast<VkDeviceSize>(w) * h * 4 * 2);
    // Both views as packed RGBA8 (R first), as the images and buffers below hold them.
    std::vector<uint8_t> staging_pixels(static_cast<size_t>(w) * h * 4 * 2);
    for (int v = 0; v < 2; ++v)
      for (int i = 0; i < w * h; ++i) {
        std::memcpy(&staging_pixels[(static_cast<size_t>(v) * w * h + i) * 4], &rgb[v][i * 3], 3);
        staging_pixels[(static_cast<size_t>(v) * w * h + i) * 4 + 3] = 255;
      }
    std::memcpy(staging.mapped, staging_pixels.data(), staging_pixels.size());
    VkCommandBuffer upload = app.begin_commands();
    for (int v = 0; v < 2; ++v) {
      transition(upload, inputs[v].image, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 0,
                 VK_ACCESS_TRANSFER_WRITE_BIT);
      VkBufferImageCopy region{};
      region.bufferOffset = static_cast<VkDeviceSize>(v) * w * h * 4;
      region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
      region.imageExtent = {static_cast<uint32_t>(w), static_cast<uint32_t>(h), 1};
      vkCmdCopyBufferToImage(upload, staging.buffer, inputs[v].image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 1, &region);
      transition(upload, inputs[v].image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                 VK_ACCESS_TRANSFER_WRITE_BIT, VK_ACCESS_TRANSFER_READ_BIT);
    }
    transition(upload, depth_image.image, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 0,
               VK_ACCESS_TRANSFER_WRITE_BIT);
    app.submit_and_wait(upload);

    // vkdps on the application's device and queue.
    auto context = std::make_shared<vkdps::Context>(
        vkdps::ExternalVulkan{app.instance, app.physical, app.device, app.queue, app.family, &vkGetInstanceProcAddr});
    auto weights = vkdps::Weights::load(argv[1]);
    auto dpsnet = std::make_unique<vkdps::DepthEstimator>(context, weights);

    const double f = 0.9 * w;
    vkdps::Camera ref_cam{{f, 0, w / 2.0, 0, f, h / 2.0, 0, 0, 1}, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}};
    vkdps::Camera src_cam{ref_cam.K, {1, 0, 0, -0.1, 0, 1, 0, 0, 0, 0, 1, 0}};
    vkdps::DepthRequest gpu_request;
    // Three labels: the soft-argmin of random weights' nearly flat softmax lies near label 1,
    // so some pixels regress beyond the far limit (3 * min_depth) and are masked, and the
    // comparisons below see masked and valid pixels both.
    gpu_request.labels = 3;
    gpu_request.reference.camera = ref_cam;
    gpu_request.reference.image.width = w;
    gpu_request.reference.image.height = h;
    gpu_request.reference.image.vk_image = inputs[0].image;
    vkdps::View src_view;
    src_view.camera = src_cam;
    src_view.image.width = w;
    src_view.image.height = h;
    src_view.image.vk_image = inputs[1].image;
    gpu_request.sources.push_back(src_view);
    gpu_request.depth_image = depth_image.image;
    // The device copies are masked as the host results are (0 = no valid depth) unless
    // raw_depth, which step 5 asks for.

    // 1. Recorded into the application's command buffer, submitted by it.
    VkCommandBuffer cmd = app.begin_commands();
    dpsnet->record(cmd, gpu_request);
    // The depth image is ready for the application's next commands: read it back.
    transition(cmd, depth_image.image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
               VK_ACCESS_TRANSFER_WRITE_BIT, VK_ACCESS_TRANSFER_READ_BIT);
    VkBufferImageCopy region{};
    region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    region.imageExtent = {static_cast<uint32_t>(w), static_cast<uint32_t>(h), 1};
    vkCmdCopyImageToBuffer(cmd, depth_image.image, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, staging.buffer, 1, &region);
    app.submit_and_wait(cmd);
    vkdps::DepthResult recorded = dpsnet->collect();
    std::vector<float> from_image(static_cast<size_t>(w) * h);
    std::memcpy(from_image.data(), staging.mapped, from_image.size() * 4);

    // 2. The same request from host memory, synchronous.
    vkdps::DepthRequest host_request = gpu_request;
    host_request.reference.image = {w, h, rgb[0].data()};
    host_request.sources[0].image = {w, h, rgb[1].data()};
    host_request.depth_image = VK_NULL_HANDLE;
    vkdps::DepthResult host = dpsnet->run(host_request);

    // 3. Asynchronous submit of the device request.
    gpu_request.depth_image = VK_NULL_HANDLE;
    vkdps::Submission pending = dpsnet->submit(gpu_request);
    vkdps::DepthResult async = pending.wait();

    // 4. Inputs from the application's VkBuffers of packed RGBA8 pixels, the depth
    // into its VkBuffer, all at offsets inside one buffer; the depth range starts as NaN.
    const VkDeviceSize image_bytes = static_cast<VkDeviceSize>(w) * h * 4, first_offset = 64,
                       depth_offset = first_offset + 2 * image_bytes + 128;
    HostBuffer app_buffer = make_host_buffer(app, depth_offset + image_bytes);
    std::memcpy(static_cast<uint8_t*>(app_buffer.mapped) + first_offset, staging_pixels.data(), 2 * image_bytes);
    float* depth_in_buffer = reinterpret_cast<float*>(static_cast<uint8_t*>(app_buffer.mapped) + depth_offset);
    std::fill(depth_in_buffer, depth_in_buffer + static_cast<size_t>(w) * h, std::nanf(""));
    vkdps::DepthRequest buffer_request = host_request;
    for (int v = 0; v < 2; ++v) {
      vkdps::Image& image = v == 0 ? buffer_request.reference.image : buffer_request.sources[0].image;
      image = {w, h};
      image.vk_buffer = app_buffer.buffer;
      image.vk_buffer_offset = first_offset + v * image_bytes;
    }
    buffer_request.depth_buffer = app_buffer.buffer;
    buffer_request.depth_buffer_offset = depth_offset;
    vkdps::DepthResult buffers = dpsnet->run(buffer_request);
    std::vector<float> masked_in_buffer(depth_in_buffer, depth_in_buffer + static_cast<size_t>(w) * h);

    // 5. The same with raw_depth: the device copy is the raw depth, as the host result is.
    std::fill(depth_in_buffer, depth_in_buffer + static_cast<size_t>(w) * h, std::nanf(""));
    buffer_request.raw_depth = true;
    vkdps::DepthResult raw = dpsnet->run(buffer_request);

    size_t differ_image = 0, differ_async = 0, differ_collect = 0, differ_buffers = 0, differ_raw = 0, masked = 0;
    for (size_t i = 0; i < from_image.size(); ++i) {
      differ_image += differs(from_image[i], host.depth.values[i]);
      differ_async += differs(async.depth.values[i], host.depth.values[i]);
      differ_collect += differs(recorded.depth.values[i], host.depth.values[i]);
      differ_buffers +=
          differs(masked_in_buffer[i], host.depth.values[i]) || differs(buffers.depth.values[i], host.depth.values[i]);
      differ_raw += differs(depth_in_buffer[i], raw.depth.values[i]);
      // Where the mask applies (the raw depth is valid elsewhere with these weights), so that
      // the masked comparisons cannot pass without it.
      masked += host.depth.values[i] == 0 && raw.depth.values[i] != 0;
    }
    std::printf(
        "embed: %dx%d on %s: depth image vs host path: %zu of %zu pixels differ (%zu masked); submit(): %zu; "
        "collect(): %zu; VkBuffer inputs and depth_buffer: %zu; raw_depth: %zu\n",
        w, h, context->device().name.c_str(), differ_image, from_image.size(), masked, differ_async, differ_collect,
        differ_buffers, differ_raw);

    destroy(app, app_buffer);
    destroy(app, staging);
    for (Image* img : {&inputs[0], &inputs[1], &depth_image}) {
      vkDestroyImage(app.device, img->image, nullptr);
      vkFreeMemory(app.device, img->memory, nullptr);
    }
    // vkdps's objects go before the device they live on; the device stays the application's.
    dpsnet.reset();
    context.reset();
    vkDestroyCommandPool(app.device, app.pool, nullptr);
    vkDestroyDevice(app.device, nullptr);
    vkDestroyInstance(app.instance, nullptr);
    const bool same = differ_image == 0 && differ_async == 0 && differ_collect == 0 && differ_buffers == 0;
    return same && differ_raw == 0 && masked > 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "embed: %s\n", e.what());
    return 1;
  }
}
