// PNG files of any image OpenCV encodes, for the layers above io (masks, error
// maps); not part of the installed io headers, which name no OpenCV type.
#pragma once

#include <string>

namespace cv {
class Mat;
}

namespace vkdps::io {

// Any image OpenCV encodes as PNG (8- or 16-bit, 1, 3 or 4 channels in BGR
// order), written atomically; throws vkdps::Error(Io) when it cannot be.
void write_png(const std::string& path, const cv::Mat& image);

}  // namespace vkdps::io
