# TEST FIXTURE: mock of PX4's cmake/px4_add_library.cmake (see tests/px4_mock/README.md).
function(px4_add_library target)
	add_library(${target} STATIC EXCLUDE_FROM_ALL ${ARGN})
	target_compile_definitions(${target} PRIVATE MODULE_NAME="${target}")
	add_dependencies(${target} uorb_headers)
	target_link_libraries(${target} PRIVATE prebuild_targets)
endfunction()
