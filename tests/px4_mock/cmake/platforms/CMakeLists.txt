# TEST FIXTURE (tests/px4_mock/README.md): platforms/common, where PX4 defines px4_work_queue
# (px4_add_library, a static library) and px4_platform, after the external modules.
px4_add_library(px4_work_queue ${PX4_MOCK_STUB})
add_library(px4_platform STATIC ${PX4_MOCK_STUB})
target_link_libraries(px4_platform prebuild_targets px4_work_queue)
