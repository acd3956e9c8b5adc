# `cmake --install`: the shared and static libraries, the public headers, the
# CLI, the weights format's description, a CMake package (find_package(vkdps) then
# vkdps::vkdps or vkdps::vkdps_static) and a pkg-config file.
include(CMakePackageConfigHelpers)

install(TARGETS vkdps_shared vkdps_core EXPORT vkdpsTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS vkdps RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/vkdps DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES weights/FORMAT.md DESTINATION ${CMAKE_INSTALL_DATADIR}/vkdps)

set(VKDPS_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/vkdps)
install(EXPORT vkdpsTargets NAMESPACE vkdps:: DESTINATION ${VKDPS_CMAKE_DIR})
configure_package_config_file(${CMAKE_CURRENT_LIST_DIR}/vkdpsConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfig.cmake INSTALL_DESTINATION ${VKDPS_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/vkdpsConfigVersion.cmake
  DESTINATION ${VKDPS_CMAKE_DIR})

file(RELATIVE_PATH VKDPS_PC_TO_PREFIX ${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig ${CMAKE_INSTALL_PREFIX})
configure_file(${CMAKE_CURRENT_LIST_DIR}/vkdps.pc.in ${CMAKE_CURRENT_BINARY_DIR}/vkdps.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/vkdps.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
