/* TEST FIXTURE (tests/px4_mock/README.md): the one source of the mock PX4 libraries. */
int px4_mock_stub(void);
int px4_mock_stub(void) { return 0; }
