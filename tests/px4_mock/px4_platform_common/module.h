/* TEST FIXTURE: minimal mock of PX4's px4_platform_common/module.h (see tests/px4_mock/README.md).
 * Default, as PX4 main (PR #26476): the non-template ModuleBase with a Descriptor; like the real
 * header it declares no ModuleBase template, so `ModuleBase<T>` does not compile against it.
 * -DPX4_MOCK_API_V1_16: ModuleBase<T> (CRTP, PX4 <= v1.16) instead. */
#pragma once

#include <px4_platform_common/atomic.h>
#include <px4_platform_common/defines.h>
#include <px4_platform_common/log.h>

#include <cstring>

#ifndef PX4_MOCK_API_V1_16

class ModuleBase
{
public:
	struct Descriptor {
		Descriptor(int (*ts)(int, char **), int (*cc)(int, char **), int (*pu)(const char *))
			: task_spawn(ts), custom_command(cc), print_usage(pu) {}

		int (*task_spawn)(int argc, char *argv[]);
		int (*custom_command)(int argc, char *argv[]);
		int (*print_usage)(const char *reason);
		px4::atomic<ModuleBase *> object{nullptr};
		int task_id{-1};
	};

	ModuleBase() = default;
	virtual ~ModuleBase() = default;

	static int main(Descriptor &desc, int argc, char *argv[]);
	static int start_command(Descriptor &desc, int argc, char *argv[]);
	static int stop_command(Descriptor &desc);
	static int status_command(Descriptor &desc);
	static void exit_and_cleanup(Descriptor &desc);
	static bool is_running(const Descriptor &desc) { return desc.task_id != -1; }
	static int wait_until_running(Descriptor &desc, int timeout_ms = 1000);

	virtual void run() {}
	virtual int print_status();
	virtual void request_stop() { _task_should_exit.store(true); }
	bool should_exit() const { return _task_should_exit.load(); }

	template<typename T>
	static T *get_instance(Descriptor &desc) { return static_cast<T *>(desc.object.load()); }

	static constexpr int task_id_is_work_queue = -2;

protected:
	px4::atomic_bool _task_should_exit{false};
};

#else

template<class T>
class ModuleBase
{
public:
	ModuleBase() = default;
	virtual ~ModuleBase() = default;

	static int main(int argc, char *argv[])
	{
		if (argc <= 1 || strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "help") == 0) {
			return T::print_usage();
		}

		if (strcmp(argv[1], "start") == 0) {
			return start_command_base(argc - 1, argv + 1);
		}

		if (strcmp(argv[1], "status") == 0) {
			return status_command();
		}

		if (strcmp(argv[1], "stop") == 0) {
			return stop_command();
		}

		return T::custom_command(argc - 1, argv + 1);
	}

	static int start_command_base(int argc, char *argv[])
	{
		if (is_running()) {
			PX4_ERR("Task already running");
			return -1;
		}

		return T::task_spawn(argc, argv);
	}

	/** mock: requests the stop; the work item exits on its next Run() */
	static int stop_command()
	{
		T *object = _object.load();

		if (is_running() && object) {
			object->request_stop();
		}

		return 0;
	}

	static int status_command()
	{
		T *object = _object.load();

		if (is_running() && object) {
			return object->print_status();
		}

		PX4_INFO("not running");
		return -1;
	}

	virtual int print_status() { PX4_INFO("running"); return 0; }
	virtual void run() {}
	static bool is_running() { return _task_id != -1; }

protected:
	virtual void request_stop() { _task_should_exit.store(true); }
	bool should_exit() const { return _task_should_exit.load(); }

	static void exit_and_cleanup()
	{
		delete _object.load();
		_object.store(nullptr);
		_task_id = -1;
	}

	static T *get_instance() { return _object.load(); }

	static px4::atomic<T *> _object;
	static int _task_id;
	static constexpr const int task_id_is_work_queue = -2;

private:
	px4::atomic_bool _task_should_exit{false};
};

template<class T>
px4::atomic<T *> ModuleBase<T>::_object{nullptr};

template<class T>
int ModuleBase<T>::_task_id = -1;

#endif

__BEGIN_DECLS
__EXPORT void PRINT_MODULE_DESCRIPTION(const char *description);
__EXPORT void PRINT_MODULE_USAGE_NAME(const char *executable_name, const char *category);
__EXPORT void PRINT_MODULE_USAGE_SUBCATEGORY(const char *subcategory);
__EXPORT void PRINT_MODULE_USAGE_NAME_SIMPLE(const char *executable_name, const char *category);
__EXPORT void PRINT_MODULE_USAGE_COMMAND_DESCR(const char *name, const char *description);
__EXPORT void PRINT_MODULE_USAGE_PARAM_INT(char option_char, int default_val, int min_val, int max_val,
		const char *description, bool is_optional);
__EXPORT void PRINT_MODULE_USAGE_PARAM_FLOAT(char option_char, float default_val, float min_val, float max_val,
		const char *description, bool is_optional);
__EXPORT void PRINT_MODULE_USAGE_PARAM_FLAG(char option_char, const char *description, bool is_optional);
__EXPORT void PRINT_MODULE_USAGE_PARAM_STRING(char option_char, const char *default_val, const char *values,
		const char *description, bool is_optional);
__EXPORT void PRINT_MODULE_USAGE_PARAM_COMMENT(const char *comment);
__EXPORT void PRINT_MODULE_USAGE_ARG(const char *values, const char *description, bool is_optional);
__END_DECLS

#define PRINT_MODULE_USAGE_COMMAND(name) \
	PRINT_MODULE_USAGE_COMMAND_DESCR(name, NULL);

#define PRINT_MODULE_USAGE_DEFAULT_COMMANDS() \
	PRINT_MODULE_USAGE_COMMAND("stop"); \
	PRINT_MODULE_USAGE_COMMAND_DESCR("status", "print status info");
