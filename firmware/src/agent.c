/* The learning agent (see agent.h). */
#include "agent.h"
#include "explore.h"
#include "proto.h"
#include "qlearn.h"

XDATA uint8_t agent_config[CONFIG_LEN];
uint8_t agent_mode;
IDATA uint8_t agent_configured;
uint16_t agent_cells;
IDATA int8_t agent_reward;
IDATA uint8_t agent_rewarded;

static IDATA uint8_t have_previous; /* prev_cell / prev_action describe the move just made */
static IDATA uint8_t prev_cell;
static IDATA uint8_t prev_action;
static IDATA uint8_t have_energy;
static IDATA uint16_t prev_energy;

uint8_t agent_configure(const XDATA uint8_t *payload)
{
    uint8_t i, width = payload[CFG_OFF_WIDTH], height = payload[CFG_OFF_HEIGHT];

    /* validate, then commit: a refused CONFIG leaves every table, parameter and the cell count as they were */
    if ((payload[CFG_OFF_FEATURES] & (uint8_t)~FEATURES_ALL) || width == 0 || width > MAX_GRID_SIDE || height == 0 ||
        height > MAX_GRID_SIDE || (payload[CFG_OFF_TEMPERATURE] | payload[CFG_OFF_TEMPERATURE + 1]) == 0 ||
        payload[CFG_OFF_GOAL] >= (uint16_t)width * height)
        return NAK_BAD_ARG;
    agent_cells = (uint16_t)width * height;

    for (i = 0; i < CONFIG_LEN; i++)
        agent_config[i] = payload[i];
    learn_features = agent_config[CFG_OFF_FEATURES];
    learn_alpha = agent_config[CFG_OFF_ALPHA];
    learn_gamma = agent_config[CFG_OFF_GAMMA];

    qlearn_layout(agent_cells);
    qlearn_start();
    qlearn_config_potential(agent_config);
    explore_config(agent_config);
    explore_restamp();
    agent_mode = MODE_IDLE;
    agent_configured = 1;
    have_energy = 0;
    have_previous = 0;
    return 0;
}

void agent_forget_previous(void)
{
    have_previous = 0;
}

void agent_set_mode(uint8_t mode)
{
    agent_mode = mode;
    have_previous = 0;
}

uint8_t agent_step(void)
{
    /* the frame buffer at a fixed address: one MOV DPTR,#addr per field */
    uint8_t cell = proto_rx_payload[SENSOR_OFF_CELL];
    uint8_t proximity = proto_rx_payload[SENSOR_OFF_PROXIMITY];
    uint8_t flags = proto_rx_payload[SENSOR_OFF_FLAGS];
    uint16_t energy = ((uint16_t)proto_rx_payload[SENSOR_OFF_ENERGY + 1] << 8) | proto_rx_payload[SENSOR_OFF_ENERGY];
    uint8_t masked = learn_features & FEATURE_MASK;
    uint8_t learning = agent_mode == MODE_LEARNING;
    uint8_t allowed, action;

    if (flags & FLAG_EPISODE_START)
        have_previous = 0;

    /* step 5: the reward from the change of the robot's energy */
    agent_reward = 0;
    if (have_previous && have_energy) {
        if (energy > prev_energy)
            agent_reward = 1;
        else if ((uint16_t)(prev_energy - energy) >= ENERGY_COLLISION_THRESHOLD)
            agent_reward = -1;
    }
    agent_rewarded = have_previous;
    prev_energy = energy;
    have_energy = 1;

    if (learning) {
        /* step 2: the sparse state matrix: blocked neighbours and bumped moves are never chosen again */
        if (masked) {
            blocked_base[cell] |= proximity;
            if ((flags & FLAG_BUMP) && have_previous)
                blocked_base[prev_cell] |= (uint8_t)(1u << prev_action);
        }
        /* step 7: equation (1) for the previous move */
        if (have_previous)
            qlearn_update(prev_cell, prev_action, agent_reward, cell, (flags & FLAG_AT_GOAL) != 0);
    }

    if (flags & (FLAG_AT_GOAL | FLAG_EPISODE_END)) {
        have_previous = 0;
        return ACTION_NONE;
    }

    /* step 3: selection */
    allowed = ALL_ACTIONS;
    if (masked) {
        allowed = (uint8_t)~(blocked_base[cell] | proximity);
        if (allowed == 0)
            allowed = ALL_ACTIONS; /* boxed in: let the world say so */
    }
    if (learning) {
        action = explore_boltzmann(cell, allowed);
        explore_note_tried(cell, action);
    } else {
        action = qlearn_argmax(cell, allowed);
    }
    have_previous = 1;
    prev_cell = cell;
    prev_action = action;
    return action;
}
