# VKDPS_SANITIZE: build every target with GCC/Clang sanitizers, e.g.
#   cmake -S . -B build-asan -DVKDPS_SANITIZE=address,undefined
# Included before any target is defined, so the flags reach all of them
# (the library, the tools and every test).
set(VKDPS_SANITIZE "" CACHE STRING "Sanitizers to build with: empty (none) or address,undefined")
set_property(CACHE VKDPS_SANITIZE PROPERTY STRINGS "" "address,undefined")

if(VKDPS_SANITIZE)
  string(REPLACE "," ";" _vkdps_sanitizers "${VKDPS_SANITIZE}")
  foreach(_sanitizer IN LISTS _vkdps_sanitizers)
    if(NOT _sanitizer MATCHES "^(address|undefined)$")
      message(FATAL_ERROR "VKDPS_SANITIZE: unsupported sanitizer '${_sanitizer}' (use address,undefined)")
    endif()
  endforeach()
  # Frame pointers give complete stacks in reports and -g1 (line tables only,
  # cheaper to build than -g) gives them file:line. With recovery off the
  # first finding aborts the process, so no test can pass while a sanitizer
  # complains.
  add_compile_options(-fsanitize=${VKDPS_SANITIZE} -fno-omit-frame-pointer
                      -fno-sanitize-recover=all -g1)
  add_link_options(-fsanitize=${VKDPS_SANITIZE})
endif()
