# `cmake --install`: the shared and static libraries, the io component's
# library, the public headers, the CLI, the weights format's description and
# the embedding guide, the host-pixels and embedding examples' sources, a CMake
# package and pkg-config files (vkdps, vkdps_io; both put the library folder on
# the consumer's rpath). The package: find_package(vkdps) gives vkdps::vkdps (needs
# only Vulkan); COMPONENTS io adds vkdps::io (scenes, images, depth files; also
# only Vulkan to the consumer), COMPONENTS static vkdps::vkdps_static (which
# carries OpenCV and libzip to the final link).
include(CMakePackageConfigHelpers)

install(TARGETS vkdps_shared EXPORT vkdpsTargets LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS vkdps_io_shared EXPORT vkdpsIoTargets LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS vkdps_core EXPORT vkdpsStaticTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS vkdps RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/vkdps DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES weights/FORMAT.md docs/embedding.md DESTINATION ${CMAKE_INSTALL_DATADIR}/vkdps)
foreach(example host_pixels embed)
  install(FILES examples/${example}/CMakeLists.txt examples/${example}/main.cpp
          DESTINATION ${CMAKE_INSTALL_DATADIR}/vkdps/examples/${example})
endforeach()

set(VKDPS_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/vkdps)
foreach(set vkdpsTargets vkdpsIoTargets vkdpsStaticTargets)
  install(EXPORT ${set} NAMESPACE vkdps:: DESTINATION ${VKDPS_CMAKE_DIR})
endforeach()
configure_package_config_file(${CMAKE_CURRENT_LIST_DIR}/vkdpsConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfig.cmake INSTALL_DESTINATION ${VKDPS_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfigVersion.cmake
  DESTINATION ${VKDPS_CMAKE_DIR})

file(RELATIVE_PATH VKDPS_PC_TO_PREFIX ${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig ${CMAKE_INSTALL_PREFIX})
foreach(pc vkdps vkdps_io)
  configure_file(${CMAKE_CURRENT_LIST_DIR}/${pc}.pc.in ${CMAKE_CURRENT_BINARY_DIR}/${pc}.pc @ONLY)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/${pc}.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
endforeach()
