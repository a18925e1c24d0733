# TEST FIXTURE (tests/px4_mock/README.md): PX4's src/lib libraries a module links.
px4_add_library(systemlib ${PX4_MOCK_STUB})
add_library(perf STATIC ${PX4_MOCK_STUB})
