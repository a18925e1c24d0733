/* TEST FIXTURE: minimal mock of PX4's px4_platform_common/module_params.h and param.h
 * (see tests/px4_mock/README.md). px4_parameters.hpp (the px4::params enum) is written by
 * the test from the generated module.yaml, as PX4's build generates it. Parameter values
 * live in the mock runtime (px4_mock_param_value / px4_mock_param_set). */
#pragma once

#include <cstdint>

#include "px4_parameters.hpp"

float px4_mock_param_value(int index);
void px4_mock_param_set(int index, float value);

/* lib/parameters/param.h: parameters of other modules by name (e.g. control_allocator's
 * CA_ROTOR*), set by the test driver with px4_mock_param_set_named; C++ has the typed
 * param_get overloads of PX4's param.h. */
typedef uint16_t param_t;
#define PARAM_INVALID ((uint16_t)0xffff)
param_t param_find(const char *name);
int param_get(param_t param, float *val);
int param_get(param_t param, int32_t *val);
void px4_mock_param_set_named(const char *name, float value);
void px4_mock_param_clear_named();

template<px4::params p>
class ParamFloat
{
public:
	ParamFloat() { update(); }
	float get() const { return _val; }
	bool update() { _val = px4_mock_param_value(static_cast<int>(p)); return true; }
private:
	float _val{};
};

template<px4::params p>
class ParamInt
{
public:
	ParamInt() { update(); }
	int32_t get() const { return _val; }
	bool update() { _val = static_cast<int32_t>(px4_mock_param_value(static_cast<int>(p))); return true; }
private:
	int32_t _val{};
};

template<px4::params p>
class ParamBool
{
public:
	ParamBool() { update(); }
	bool get() const { return _val; }
	bool update() { _val = px4_mock_param_value(static_cast<int>(p)) > 0.5f; return true; }
private:
	bool _val{};
};

class ModuleParams
{
public:
	explicit ModuleParams(ModuleParams *parent) { (void)parent; }
	ModuleParams(const ModuleParams &) = delete;
	ModuleParams &operator=(const ModuleParams &) = delete;
	virtual ~ModuleParams() = default;

protected:
	virtual void updateParams() { updateParamsImpl(); }
	virtual void updateParamsImpl() {}
};

/* DEFINE_PARAMETERS((ParamFloat<px4::params::X>) _param_x, ...): one member per entry and an
 * updateParamsImpl() that re-reads them; at most 64 entries in this mock. */
#define PX4_MOCK_STRIP(...) __VA_ARGS__
#define PX4_MOCK_DROP(...)
#define PX4_MOCK_DECLARE(entry) PX4_MOCK_STRIP entry;
#define PX4_MOCK_UPDATE(entry) PX4_MOCK_DROP entry.update();
#define PX4_MOCK_FE_1(m, x) m(x)
#define PX4_MOCK_FE_2(m, x, ...) m(x) PX4_MOCK_FE_1(m, __VA_ARGS__)
#define PX4_MOCK_FE_3(m, x, ...) m(x) PX4_MOCK_FE_2(m, __VA_ARGS__)
#define PX4_MOCK_FE_4(m, x, ...) m(x) PX4_MOCK_FE_3(m, __VA_ARGS__)
#define PX4_MOCK_FE_5(m, x, ...) m(x) PX4_MOCK_FE_4(m, __VA_ARGS__)
#define PX4_MOCK_FE_6(m, x, ...) m(x) PX4_MOCK_FE_5(m, __VA_ARGS__)
#define PX4_MOCK_FE_7(m, x, ...) m(x) PX4_MOCK_FE_6(m, __VA_ARGS__)
#define PX4_MOCK_FE_8(m, x, ...) m(x) PX4_MOCK_FE_7(m, __VA_ARGS__)
#define PX4_MOCK_FE_9(m, x, ...) m(x) PX4_MOCK_FE_8(m, __VA_ARGS__)
#define PX4_MOCK_FE_10(m, x, ...) m(x) PX4_MOCK_FE_9(m, __VA_ARGS__)
#define PX4_MOCK_FE_11(m, x, ...) m(x) PX4_MOCK_FE_10(m, __VA_ARGS__)
#define PX4_MOCK_FE_12(m, x, ...) m(x) PX4_MOCK_FE_11(m, __VA_ARGS__)
#define PX4_MOCK_FE_13(m, x, ...) m(x) PX4_MOCK_FE_12(m, __VA_ARGS__)
#define PX4_MOCK_FE_14(m, x, ...) m(x) PX4_MOCK_FE_13(m, __VA_ARGS__)
#define PX4_MOCK_FE_15(m, x, ...) m(x) PX4_MOCK_FE_14(m, __VA_ARGS__)
#define PX4_MOCK_FE_16(m, x, ...) m(x) PX4_MOCK_FE_15(m, __VA_ARGS__)
#define PX4_MOCK_FE_17(m, x, ...) m(x) PX4_MOCK_FE_16(m, __VA_ARGS__)
#define PX4_MOCK_FE_18(m, x, ...) m(x) PX4_MOCK_FE_17(m, __VA_ARGS__)
#define PX4_MOCK_FE_19(m, x, ...) m(x) PX4_MOCK_FE_18(m, __VA_ARGS__)
#define PX4_MOCK_FE_20(m, x, ...) m(x) PX4_MOCK_FE_19(m, __VA_ARGS__)
#define PX4_MOCK_FE_21(m, x, ...) m(x) PX4_MOCK_FE_20(m, __VA_ARGS__)
#define PX4_MOCK_FE_22(m, x, ...) m(x) PX4_MOCK_FE_21(m, __VA_ARGS__)
#define PX4_MOCK_FE_23(m, x, ...) m(x) PX4_MOCK_FE_22(m, __VA_ARGS__)
#define PX4_MOCK_FE_24(m, x, ...) m(x) PX4_MOCK_FE_23(m, __VA_ARGS__)
#define PX4_MOCK_FE_25(m, x, ...) m(x) PX4_MOCK_FE_24(m, __VA_ARGS__)
#define PX4_MOCK_FE_26(m, x, ...) m(x) PX4_MOCK_FE_25(m, __VA_ARGS__)
#define PX4_MOCK_FE_27(m, x, ...) m(x) PX4_MOCK_FE_26(m, __VA_ARGS__)
#define PX4_MOCK_FE_28(m, x, ...) m(x) PX4_MOCK_FE_27(m, __VA_ARGS__)
#define PX4_MOCK_FE_29(m, x, ...) m(x) PX4_MOCK_FE_28(m, __VA_ARGS__)
#define PX4_MOCK_FE_30(m, x, ...) m(x) PX4_MOCK_FE_29(m, __VA_ARGS__)
#define PX4_MOCK_FE_31(m, x, ...) m(x) PX4_MOCK_FE_30(m, __VA_ARGS__)
#define PX4_MOCK_FE_32(m, x, ...) m(x) PX4_MOCK_FE_31(m, __VA_ARGS__)
#define PX4_MOCK_FE_33(m, x, ...) m(x) PX4_MOCK_FE_32(m, __VA_ARGS__)
#define PX4_MOCK_FE_34(m, x, ...) m(x) PX4_MOCK_FE_33(m, __VA_ARGS__)
#define PX4_MOCK_FE_35(m, x, ...) m(x) PX4_MOCK_FE_34(m, __VA_ARGS__)
#define PX4_MOCK_FE_36(m, x, ...) m(x) PX4_MOCK_FE_35(m, __VA_ARGS__)
#define PX4_MOCK_FE_37(m, x, ...) m(x) PX4_MOCK_FE_36(m, __VA_ARGS__)
#define PX4_MOCK_FE_38(m, x, ...) m(x) PX4_MOCK_FE_37(m, __VA_ARGS__)
#define PX4_MOCK_FE_39(m, x, ...) m(x) PX4_MOCK_FE_38(m, __VA_ARGS__)
#define PX4_MOCK_FE_40(m, x, ...) m(x) PX4_MOCK_FE_39(m, __VA_ARGS__)
#define PX4_MOCK_FE_41(m, x, ...) m(x) PX4_MOCK_FE_40(m, __VA_ARGS__)
#define PX4_MOCK_FE_42(m, x, ...) m(x) PX4_MOCK_FE_41(m, __VA_ARGS__)
#define PX4_MOCK_FE_43(m, x, ...) m(x) PX4_MOCK_FE_42(m, __VA_ARGS__)
#define PX4_MOCK_FE_44(m, x, ...) m(x) PX4_MOCK_FE_43(m, __VA_ARGS__)
#define PX4_MOCK_FE_45(m, x, ...) m(x) PX4_MOCK_FE_44(m, __VA_ARGS__)
#define PX4_MOCK_FE_46(m, x, ...) m(x) PX4_MOCK_FE_45(m, __VA_ARGS__)
#define PX4_MOCK_FE_47(m, x, ...) m(x) PX4_MOCK_FE_46(m, __VA_ARGS__)
#define PX4_MOCK_FE_48(m, x, ...) m(x) PX4_MOCK_FE_47(m, __VA_ARGS__)
#define PX4_MOCK_FE_49(m, x, ...) m(x) PX4_MOCK_FE_48(m, __VA_ARGS__)
#define PX4_MOCK_FE_50(m, x, ...) m(x) PX4_MOCK_FE_49(m, __VA_ARGS__)
#define PX4_MOCK_FE_51(m, x, ...) m(x) PX4_MOCK_FE_50(m, __VA_ARGS__)
#define PX4_MOCK_FE_52(m, x, ...) m(x) PX4_MOCK_FE_51(m, __VA_ARGS__)
#define PX4_MOCK_FE_53(m, x, ...) m(x) PX4_MOCK_FE_52(m, __VA_ARGS__)
#define PX4_MOCK_FE_54(m, x, ...) m(x) PX4_MOCK_FE_53(m, __VA_ARGS__)
#define PX4_MOCK_FE_55(m, x, ...) m(x) PX4_MOCK_FE_54(m, __VA_ARGS__)
#define PX4_MOCK_FE_56(m, x, ...) m(x) PX4_MOCK_FE_55(m, __VA_ARGS__)
#define PX4_MOCK_FE_57(m, x, ...) m(x) PX4_MOCK_FE_56(m, __VA_ARGS__)
#define PX4_MOCK_FE_58(m, x, ...) m(x) PX4_MOCK_FE_57(m, __VA_ARGS__)
#define PX4_MOCK_FE_59(m, x, ...) m(x) PX4_MOCK_FE_58(m, __VA_ARGS__)
#define PX4_MOCK_FE_60(m, x, ...) m(x) PX4_MOCK_FE_59(m, __VA_ARGS__)
#define PX4_MOCK_FE_61(m, x, ...) m(x) PX4_MOCK_FE_60(m, __VA_ARGS__)
#define PX4_MOCK_FE_62(m, x, ...) m(x) PX4_MOCK_FE_61(m, __VA_ARGS__)
#define PX4_MOCK_FE_63(m, x, ...) m(x) PX4_MOCK_FE_62(m, __VA_ARGS__)
#define PX4_MOCK_FE_64(m, x, ...) m(x) PX4_MOCK_FE_63(m, __VA_ARGS__)
#define PX4_MOCK_PICK(_1, _2, _3, _4, _5, _6, _7, _8, _9, _10, _11, _12, _13, _14, _15, _16, _17, _18, _19, _20, _21, _22, _23, _24, _25, _26, _27, _28, _29, _30, _31, _32, _33, _34, _35, _36, _37, _38, _39, _40, _41, _42, _43, _44, _45, _46, _47, _48, _49, _50, _51, _52, _53, _54, _55, _56, _57, _58, _59, _60, _61, _62, _63, _64, NAME, ...) NAME
#define PX4_MOCK_FOR_EACH(m, ...) \
	PX4_MOCK_PICK(__VA_ARGS__, PX4_MOCK_FE_64, PX4_MOCK_FE_63, PX4_MOCK_FE_62, PX4_MOCK_FE_61, PX4_MOCK_FE_60, PX4_MOCK_FE_59, PX4_MOCK_FE_58, PX4_MOCK_FE_57, PX4_MOCK_FE_56, PX4_MOCK_FE_55, PX4_MOCK_FE_54, PX4_MOCK_FE_53, PX4_MOCK_FE_52, PX4_MOCK_FE_51, PX4_MOCK_FE_50, PX4_MOCK_FE_49, PX4_MOCK_FE_48, PX4_MOCK_FE_47, PX4_MOCK_FE_46, PX4_MOCK_FE_45, PX4_MOCK_FE_44, PX4_MOCK_FE_43, PX4_MOCK_FE_42, PX4_MOCK_FE_41, PX4_MOCK_FE_40, PX4_MOCK_FE_39, PX4_MOCK_FE_38, PX4_MOCK_FE_37, PX4_MOCK_FE_36, PX4_MOCK_FE_35, PX4_MOCK_FE_34, PX4_MOCK_FE_33, PX4_MOCK_FE_32, PX4_MOCK_FE_31, PX4_MOCK_FE_30, PX4_MOCK_FE_29, PX4_MOCK_FE_28, PX4_MOCK_FE_27, PX4_MOCK_FE_26, PX4_MOCK_FE_25, PX4_MOCK_FE_24, PX4_MOCK_FE_23, PX4_MOCK_FE_22, PX4_MOCK_FE_21, PX4_MOCK_FE_20, PX4_MOCK_FE_19, PX4_MOCK_FE_18, PX4_MOCK_FE_17, PX4_MOCK_FE_16, PX4_MOCK_FE_15, PX4_MOCK_FE_14, PX4_MOCK_FE_13, PX4_MOCK_FE_12, PX4_MOCK_FE_11, PX4_MOCK_FE_10, PX4_MOCK_FE_9, PX4_MOCK_FE_8, PX4_MOCK_FE_7, PX4_MOCK_FE_6, PX4_MOCK_FE_5, PX4_MOCK_FE_4, PX4_MOCK_FE_3, PX4_MOCK_FE_2, PX4_MOCK_FE_1)(m, __VA_ARGS__)
#define DEFINE_PARAMETERS(...) \
	PX4_MOCK_FOR_EACH(PX4_MOCK_DECLARE, __VA_ARGS__) \
	void updateParamsImpl() override { PX4_MOCK_FOR_EACH(PX4_MOCK_UPDATE, __VA_ARGS__) }
