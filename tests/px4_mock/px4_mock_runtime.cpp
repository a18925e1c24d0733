/* TEST FIXTURE: in-process runtime behind the mock PX4 headers (see tests/px4_mock/README.md):
 * a uORB topic store with callbacks, a manually driven work queue and clock, a parameter
 * table, perf counters and logging to stdout. Not PX4 code. */

#include <drivers/drv_hrt.h>
#include <lib/perf/perf_counter.h>
#include <px4_platform_common/getopt.h>
#include <px4_platform_common/log.h>
#include <px4_platform_common/module.h>
#include <px4_platform_common/module_params.h>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
#include <uORB/SubscriptionCallback.hpp>
#include <uORB/topics/parameter_update.h>
#include <uORB/topics/rate_ctrl_status.h>
#include <uORB/topics/vehicle_angular_velocity.h>
#include <uORB/topics/vehicle_attitude.h>
#include <uORB/topics/vehicle_attitude_setpoint.h>
#include <uORB/topics/vehicle_control_mode.h>
#include <uORB/topics/vehicle_land_detected.h>
#include <uORB/topics/vehicle_rates_setpoint.h>
#include <uORB/topics/control_allocator_status.h>
#include <uORB/topics/vehicle_thrust_setpoint.h>
#include <uORB/topics/vehicle_torque_setpoint.h>

#include <algorithm>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#define PX4_MOCK_TOPIC(name) \
	extern "C" const struct orb_metadata __orb_##name = {#name, sizeof(name##_s), sizeof(name##_s), 0, 0, 1}

PX4_MOCK_TOPIC(control_allocator_status);
PX4_MOCK_TOPIC(parameter_update);
PX4_MOCK_TOPIC(rate_ctrl_status);
PX4_MOCK_TOPIC(vehicle_angular_velocity);
PX4_MOCK_TOPIC(vehicle_attitude);
PX4_MOCK_TOPIC(vehicle_attitude_setpoint);
PX4_MOCK_TOPIC(vehicle_control_mode);
PX4_MOCK_TOPIC(vehicle_land_detected);
PX4_MOCK_TOPIC(vehicle_rates_setpoint);
PX4_MOCK_TOPIC(vehicle_thrust_setpoint);
PX4_MOCK_TOPIC(vehicle_torque_setpoint);

/* ------------------------------------------------------------------ clock, log */

static hrt_abstime g_now = 1;

void px4_mock_set_time(hrt_abstime now) { g_now = now; }
extern "C" hrt_abstime hrt_absolute_time(void) { return g_now; }

extern "C" void px4_mock_log(int level, const char *fmt, ...)
{
	static const char *const names[] = {"INFO", "WARN", "ERROR", "DEBUG"};
	std::printf("%s ", names[level & 3]);
	va_list args;
	va_start(args, fmt);
	std::vprintf(fmt, args);
	va_end(args);
	std::printf("\n");
}

/* ------------------------------------------------------------------ uORB */

struct Topic {
	std::vector<unsigned char> data;
	unsigned generation{0};
	bool advertised{false}; ///< uORB::DeviceNode::_advertised of instance 0
};

static std::map<const orb_metadata *, Topic> g_topics;
static std::vector<std::pair<const orb_metadata *, uORB::SubscriptionCallback *>> g_callbacks;

unsigned px4_mock_orb_generation(const orb_metadata *meta)
{
	auto it = g_topics.find(meta);
	return it == g_topics.end() ? 0 : it->second.generation;
}

bool px4_mock_orb_copy(const orb_metadata *meta, void *dst)
{
	auto it = g_topics.find(meta);

	if (it == g_topics.end() || it->second.generation == 0) {
		return false;
	}

	std::memcpy(dst, it->second.data.data(), meta->o_size);
	return true;
}

void px4_mock_orb_publish(const orb_metadata *meta, const void *data)
{
	Topic &topic = g_topics[meta];
	const unsigned char *bytes = static_cast<const unsigned char *>(data);
	topic.data.assign(bytes, bytes + meta->o_size);
	topic.generation++;

	const auto callbacks = g_callbacks;

	for (const auto &cb : callbacks) {
		if (cb.first == meta) {
			cb.second->call();
		}
	}
}

/* as uORB::DeviceNode: one flag per instance, set by any advertiser and cleared by any
 * unadvertise (uORB::DeviceNode::unadvertise), even if another publisher is left */
void px4_mock_orb_advertise(const orb_metadata *meta) { g_topics[meta].advertised = true; }
void px4_mock_orb_unadvertise(const orb_metadata *meta) { g_topics[meta].advertised = false; }

int orb_exists(const orb_metadata *meta, int instance)
{
	auto it = g_topics.find(meta);
	return (instance == 0 && it != g_topics.end() && it->second.advertised) ? PX4_OK : PX4_ERROR;
}

void px4_mock_orb_register_callback(const orb_metadata *meta, uORB::SubscriptionCallback *callback)
{
	g_callbacks.emplace_back(meta, callback);
}

void px4_mock_orb_unregister_callback(uORB::SubscriptionCallback *callback)
{
	g_callbacks.erase(std::remove_if(g_callbacks.begin(), g_callbacks.end(),
	[callback](const auto & cb) { return cb.second == callback; }), g_callbacks.end());
}

/* ------------------------------------------------------------------ work queue */

static std::vector<px4::WorkItem *> g_items;

px4::WorkItem::WorkItem(const char *name, const wq_config_t &config)
{
	(void)name;
	(void)config;
	g_items.push_back(this);
}

px4::WorkItem::~WorkItem()
{
	g_items.erase(std::remove(g_items.begin(), g_items.end(), this), g_items.end());
}

bool px4::WorkItem::px4_mock_run_if_due(uint64_t now)
{
	const bool due = _deadline != 0 && now >= _deadline;

	if (!_pending && !due) {
		return false;
	}

	_pending = false;

	if (due) {
		_deadline = _interval ? _deadline + _interval : 0;
	}

	Run();
	return true;
}

void px4::ScheduledWorkItem::ScheduleDelayed(uint32_t delay_us)
{
	_deadline = hrt_absolute_time() + delay_us;
	_interval = 0;
}

void px4::ScheduledWorkItem::ScheduleOnInterval(uint32_t interval_us, uint32_t delay_us)
{
	_deadline = hrt_absolute_time() + delay_us + interval_us;
	_interval = interval_us;
}

int px4_mock_work_run(uint64_t now)
{
	int ran = 0;
	const auto items = g_items;

	for (px4::WorkItem *item : items) {
		// an item may delete itself (or others) while running
		if (std::find(g_items.begin(), g_items.end(), item) != g_items.end() && item->px4_mock_run_if_due(now)) {
			ran++;
		}
	}

	return ran;
}

/* ------------------------------------------------------------------ parameters */

static float g_params[512];

float px4_mock_param_value(int index) { return g_params[index]; }
void px4_mock_param_set(int index, float value) { g_params[index] = value; }

static std::vector<std::pair<std::string, float>> g_named;

void px4_mock_param_set_named(const char *name, float value)
{
	for (auto &p : g_named) {
		if (p.first == name) {
			p.second = value;
			return;
		}
	}

	g_named.emplace_back(name, value);
}

void px4_mock_param_clear_named() { g_named.clear(); }

param_t param_find(const char *name)
{
	for (size_t i = 0; i < g_named.size(); i++) {
		if (g_named[i].first == name) {
			return static_cast<param_t>(i);
		}
	}

	return PARAM_INVALID;
}

int param_get(param_t param, float *val)
{
	if (param >= g_named.size()) {
		return PX4_ERROR;
	}

	*val = g_named[param].second;
	return PX4_OK;
}

int param_get(param_t param, int32_t *val)
{
	if (param >= g_named.size()) {
		return PX4_ERROR;
	}

	*val = static_cast<int32_t>(g_named[param].second);
	return PX4_OK;
}

/* ------------------------------------------------------------------ getopt */

extern "C" int px4_getopt(int argc, char *argv[], const char *options, int *myoptind, const char **myoptarg)
{
	if (*myoptind >= argc || argv[*myoptind][0] != '-' || argv[*myoptind][1] == '\0') {
		return EOF;
	}

	const char c = argv[*myoptind][1];
	const char *spec = std::strchr(options, c);
	(*myoptind)++;

	if (spec == nullptr || c == ':') {
		return '?';
	}

	if (spec[1] == ':') {
		if (*myoptind >= argc) {
			return '?';
		}

		*myoptarg = argv[(*myoptind)++];
	}

	return c;
}

/* ------------------------------------------------------------------ perf */

struct perf_ctr_header {
	std::string name;
	perf_counter_type type;
	uint64_t events{0};
};

extern "C" perf_counter_t perf_alloc(enum perf_counter_type type, const char *name)
{
	return new perf_ctr_header{name, type, 0};
}

extern "C" void perf_free(perf_counter_t handle) { delete handle; }
extern "C" void perf_count(perf_counter_t handle) { handle->events++; }
extern "C" void perf_begin(perf_counter_t handle) { (void)handle; }
extern "C" void perf_end(perf_counter_t handle) { handle->events++; }
extern "C" void perf_cancel(perf_counter_t handle) { (void)handle; }
extern "C" void perf_set_elapsed(perf_counter_t handle, int64_t elapsed) { (void)handle; (void)elapsed; }
extern "C" uint64_t perf_event_count(perf_counter_t handle) { return handle->events; }

extern "C" void perf_print_counter(perf_counter_t handle)
{
	std::printf("PERF %s %llu\n", handle->name.c_str(), static_cast<unsigned long long>(handle->events));
}

/* ------------------------------------------------------------------ module helpers */

extern "C" void PRINT_MODULE_DESCRIPTION(const char *description) { (void)description; }
extern "C" void PRINT_MODULE_USAGE_NAME(const char *executable_name, const char *category)
{
	std::printf("USAGE %s %s\n", executable_name, category);
}
extern "C" void PRINT_MODULE_USAGE_SUBCATEGORY(const char *subcategory) { (void)subcategory; }
extern "C" void PRINT_MODULE_USAGE_NAME_SIMPLE(const char *executable_name, const char *category)
{
	(void)executable_name;
	(void)category;
}
extern "C" void PRINT_MODULE_USAGE_COMMAND_DESCR(const char *name, const char *description)
{
	(void)description;
	std::printf("USAGE_COMMAND %s\n", name);
}
extern "C" void PRINT_MODULE_USAGE_PARAM_FLAG(char option_char, const char *description, bool is_optional)
{
	(void)description;
	(void)is_optional;
	std::printf("USAGE_FLAG -%c\n", option_char);
}
extern "C" void PRINT_MODULE_USAGE_ARG(const char *values, const char *description, bool is_optional)
{
	(void)values;
	(void)description;
	(void)is_optional;
}

#ifndef PX4_MOCK_API_V1_16

int ModuleBase::main(Descriptor &desc, int argc, char *argv[])
{
	if (argc <= 1 || strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "help") == 0) {
		return desc.print_usage(nullptr);
	}

	if (strcmp(argv[1], "start") == 0) {
		return start_command(desc, argc - 1, argv + 1);
	}

	if (strcmp(argv[1], "status") == 0) {
		return status_command(desc);
	}

	if (strcmp(argv[1], "stop") == 0) {
		return stop_command(desc);
	}

	return desc.custom_command(argc - 1, argv + 1);
}

int ModuleBase::start_command(Descriptor &desc, int argc, char *argv[])
{
	if (is_running(desc)) {
		PX4_ERR("Task already running");
		return -1;
	}

	const int ret = desc.task_spawn(argc, argv);

	if (ret < 0) {
		PX4_ERR("Task start failed (%i)", ret);
	}

	return ret;
}

int ModuleBase::stop_command(Descriptor &desc)
{
	ModuleBase *object = desc.object.load();

	if (is_running(desc) && object) {
		object->request_stop();
	}

	return 0;
}

int ModuleBase::status_command(Descriptor &desc)
{
	ModuleBase *object = desc.object.load();

	if (is_running(desc) && object) {
		return object->print_status();
	}

	PX4_INFO("not running");
	return -1;
}

void ModuleBase::exit_and_cleanup(Descriptor &desc)
{
	delete desc.object.load();
	desc.object.store(nullptr);
	desc.task_id = -1;
}

int ModuleBase::print_status()
{
	PX4_INFO("running");
	return 0;
}

#endif
