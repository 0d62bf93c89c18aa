# The control core's sources, one list for the native and the ARM builds.
set(AVC_CORE_DIR ${CMAKE_CURRENT_LIST_DIR})
set(AVC_CORE_SOURCES
    ${AVC_CORE_DIR}/src/controller.cpp
    ${AVC_CORE_DIR}/src/validate.cpp)
