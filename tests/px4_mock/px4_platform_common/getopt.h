/* TEST FIXTURE: minimal mock of PX4's px4_platform_common/getopt.h (see tests/px4_mock/README.md).
 * px4_getopt: options start at argv[myoptind] (argv[0] is the command, e.g. "start"); returns
 * the option character, '?' for an unknown one, EOF when done. */
#pragma once

#include <px4_platform_common/defines.h>

#include <cstdio>

__BEGIN_DECLS
int px4_getopt(int argc, char *argv[], const char *options, int *myoptind, const char **myoptarg);
__END_DECLS
